"""Per-module mutation scores of the last ``mutmut run`` (``make mutate``), from ``mutants/``.

Score = killed / (killed + survived); timeouts count as killed (the break was noticed), mutants
that no selected test reaches ("no tests") are listed apart. ``--survivors`` lists the survivors
by function, to read with ``mutmut show NAME``.

    .venv/bin/python bench/mutation_scores.py [--survivors]
"""
from __future__ import annotations

import argparse
from collections import Counter, defaultdict
import json
from pathlib import Path
import sys

ROOT = Path(__file__).resolve().parents[1]
STATUS = {1: "killed", 3: "killed", 0: "survived", 5: "no tests", 33: "no tests", 34: "skipped", 36: "timeout",
          24: "timeout", -24: "timeout", 152: "timeout", 255: "timeout", None: "not checked"}


def module_results(mutants: Path) -> dict[str, dict[str, str]]:
    """module -> {mutant name: status}."""
    out = {}
    for meta in sorted(mutants.rglob("*.py.meta")):
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        module = str(meta.relative_to(mutants))[: -len(".meta")]
        out[module] = {k: STATUS.get(v, "suspicious") for k, v in codes.items()}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mutants", type=Path, default=ROOT / "mutants")
    ap.add_argument("--survivors", action="store_true", help="list the surviving mutants by function")
    args = ap.parse_args(argv)
    results = module_results(args.mutants)
    if not results:
        print(f"no mutmut results under {args.mutants}: run `make mutate` first", file=sys.stderr)
        return 1
    print("| module | mutants | checked | killed | timeout | survived | no tests | score |\n|---|---|---|---|---|---|---|---|")
    totals = Counter()
    for module, status in results.items():
        c = Counter(status.values())
        totals.update(c)
        tested = c["killed"] + c["timeout"] + c["survived"]
        score = f"{100 * (c['killed'] + c['timeout']) / tested:.0f} %" if tested else "-"
        print(f"| `{module}` | {len(status)} | {len(status) - c['not checked']} | {c['killed']} | {c['timeout']} "
              f"| {c['survived']} | {c['no tests']} | {score} |")
    tested = totals["killed"] + totals["timeout"] + totals["survived"]
    print(f"| all | {sum(totals.values())} | {sum(totals.values()) - totals['not checked']} | {totals['killed']} "
          f"| {totals['timeout']} | {totals['survived']} | {totals['no tests']} "
          f"| {100 * (totals['killed'] + totals['timeout']) / max(tested, 1):.0f} % |")
    if args.survivors:
        for module, status in results.items():
            by_function = defaultdict(list)
            for name, s in status.items():
                if s == "survived":
                    by_function[name.rsplit("__mutmut_", 1)[0]].append(name.rsplit("__mutmut_", 1)[1])
            for function, numbers in sorted(by_function.items()):
                print(f"{function}: {len(numbers)} ({', '.join(sorted(numbers, key=int))})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
