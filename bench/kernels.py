"""Does a calibration depend on the machine's floating-point kernels? The honesty drives (the sweep and
the latency drives of bench/honesty.py, and test_honesty.py's), each calibrated in a process of its
own under several kernel settings, compared with the first setting. Run by hand:

    .venv/bin/python bench/kernels.py [--settings haswell own threads1 sandybridge no-avx512]
                                      [--drives SPEC ...] [--jobs 2] [--out table.md] [--keep DIR]

Settings (environment changes of the calibrating process; the tests and CI never set these):

- ``haswell``: ``OPENBLAS_CORETYPE=Haswell OPENBLAS_L2_SIZE=512``, as some machines here set them;
- ``own``: both unset, OpenBLAS picks its kernel for the processor;
- ``threads1``: both unset and ``OPENBLAS_NUM_THREADS=1``;
- ``sandybridge``: ``OPENBLAS_CORETYPE=Sandybridge`` (a kernel without FMA);
- ``no-avx512``: another processor, emulated: numpy's, OpenCV's and IPP's code for a processor without
  AVX-512 (``NPY_DISABLE_CPU_FEATURES``, ``OPENCV_CPU_DISABLE``, ``OPENCV_IPP=avx2``), OpenBLAS Haswell.
  The simulated drive itself then differs in its last bits too (numpy's own sin, cos, exp, log).

A row per drive and setting: ``converged``, pairs used and the bootstrap's length (``=`` where they are
the reference's), how far each of x, y, yaw and the time offset lies from the reference's in tenths
of the larger standard error of the two, and whether the whole result is the same to the bit.
Exits with the number of rows whose decisions differ or whose estimate moved by more than a tenth.
"""
from __future__ import annotations

import argparse
from concurrent.futures import ThreadPoolExecutor
import importlib.util
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from honesty import DRIVES, LATENCY_DRIVES  # noqa: E402

UNSET = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "OPENBLAS_NUM_THREADS", "NPY_DISABLE_CPU_FEATURES",
         "OPENCV_CPU_DISABLE", "OPENCV_IPP")
SETTINGS = {
    "haswell": {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_L2_SIZE": "512"},
    "own": {},
    "threads1": {"OPENBLAS_NUM_THREADS": "1"},
    "sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge"},
    "no-avx512": {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
                  "OPENCV_CPU_DISABLE": "AVX512-SKX,AVX512-CLX,AVX_VNNI", "OPENCV_IPP": "avx2",
                  "OPENBLAS_CORETYPE": "Haswell"},
}


def test_drives() -> list[str]:
    """test/test_honesty.py's drives."""
    spec = importlib.util.spec_from_file_location("test_honesty", ROOT / "test" / "test_honesty.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return list(module.DRIVES.values())


def calibrate(spec: str, setting: str, out: Path) -> dict:
    """The result JSON of ``spec`` calibrated by bench/honesty.py in a process with ``setting``."""
    env = {k: v for k, v in os.environ.items() if k not in UNSET}
    env.update(SETTINGS[setting])
    folder = out / setting
    path = folder / (spec.replace(":", "_") + ".json")
    if path.is_file():  # a kept result (--keep) of an earlier run
        return json.loads(path.read_text())
    subprocess.run([sys.executable, str(ROOT / "bench" / "honesty.py"), "--drives", spec, "--dump", str(folder)],
                   env=env, check=False, capture_output=True)
    return json.loads(path.read_text()) if path.is_file() else {}


def compared(ref: dict, other: dict) -> tuple[list[str], bool]:
    """The row's cells against the reference, and whether a decision differs or an estimate moved
    by more than a tenth of the larger standard error."""
    if not other or not ref:
        return ["failed"] * 5, True
    cells, bad = [], False
    for key in ("converged", "pairs_used", "bootstrap_pairs"):
        same = other[key] == ref[key]
        bad |= not same
        cells.append("=" if same else f"{other[key]} (not {ref[key]})")
    tenths = []
    for key, std in (("x", ("standard_error", "x")), ("y", ("standard_error", "y")),
                     ("yaw", ("standard_error", "yaw")), ("time_offset", ("time_offset_std",))):
        se = [r[std[0]][std[1]] if len(std) == 2 else r[std[0]] for r in (ref, other)]
        scale = max(float(v or 0.0) for v in se)
        d = abs(other[key] - ref[key])
        t = 10 * d / scale if scale > 0 else (0.0 if d == 0 else float("inf"))
        bad |= t > 1.0
        tenths.append(f"{t:.2f}")
    cells.append(", ".join(tenths))
    cells.append("yes" if json.dumps(other, sort_keys=True) == json.dumps(ref, sort_keys=True) else "no")
    return cells, bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    ap.add_argument("--drives", nargs="+")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--keep", type=Path, help="keep every result JSON here, and take those already there "
                    "(default: a temporary folder)")
    args = ap.parse_args(argv)
    drives = args.drives or list(dict.fromkeys(DRIVES + LATENCY_DRIVES + test_drives()))
    with tempfile.TemporaryDirectory() as tmp:
        out = args.keep or Path(tmp)
        jobs = [(d, s) for d in drives for s in args.settings]
        with ThreadPoolExecutor(args.jobs) as pool:
            results = dict(zip(jobs, pool.map(lambda j: calibrate(*j, out), jobs)))
    head = (f"| drive | setting | converged | pairs used | bootstrap pairs | x, y, yaw, time offset: "
            f"tenths of a standard error from `{args.settings[0]}` | the same bits |\n" + "|---" * 7 + "|")
    lines, bad = [head], 0
    for d in drives:
        ref = results[(d, args.settings[0])]
        lines.append(f"| `{d}` | {args.settings[0]} | {ref.get('converged')} | {ref.get('pairs_used')} "
                     f"| {ref.get('bootstrap_pairs')} | | |")
        for s in args.settings[1:]:
            cells, wrong = compared(ref, results[(d, s)])
            bad += wrong
            lines.append(f"| | {s} | " + " | ".join(cells) + " |")
    print("\n".join(lines))
    if args.out:
        args.out.write_text("\n".join(lines) + "\n")
    return bad


if __name__ == "__main__":
    sys.exit(main())
