"""Linear algebra in a fixed order of summation: numpy's answers, and no BLAS or LAPACK call where the
calibration decides (a BLAS kernel's order of summation is the machine's, docs/design.md)."""
import ast
from pathlib import Path

import numpy as np
import pytest

from radar_lidar_calib import linalg

PACKAGE = Path(__file__).resolve().parents[1] / "radar_lidar_calib"
#: the modules whose numbers decide a registration, a gate, the bootstrap or the estimate, and those that
#: make what they decide on: the trajectory, deskewing, the readers and the simulator's recordings
DECIDING = ("register.py", "statistics.py", "change.py", "bootstrap.py", "range_bias.py", "guard.py", "pipeline.py",
            "trajectory.py", "deskew.py", "transforms.py", "frontend.py", "lidar_odometry.py", "lidar.py", "radar.py",
            "bev.py", "datasets/sources.py", "datasets/mulran.py", "datasets/radiate.py", "datasets/simulator.py",
            "datasets/sensor_models.py", "datasets/drive.py", "datasets/world.py", "datasets/raycast.py",
            "datasets/recording.py", "datasets/synthetic.py")
#: numpy functions that call BLAS or LAPACK kernels
KERNEL_CALLS = {"dot", "vdot", "inner", "matmul", "tensordot", "solve", "lstsq", "pinv", "inv", "cond", "det",
                "eig", "eigh", "eigvals", "eigvalsh", "svd", "cholesky", "qr", "multi_dot"}


def test_the_fixed_order_functions_give_numpys_answers():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((500, 4)), rng.standard_normal((500, 3))
    np.testing.assert_allclose(linalg.gram(a, b), a.T @ b, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(linalg.matmul(a[:4], b[:4]), a[:4].T.T @ b[:4], rtol=1e-12)
    stack = rng.standard_normal((7, 4, 4))
    np.testing.assert_allclose(linalg.matmul(stack, stack), stack @ stack, rtol=1e-12, atol=1e-12)
    assert linalg.dot(a[:, 0], b[:, 0]) == pytest.approx(float(a[:, 0] @ b[:, 0]), rel=1e-12)
    H = a.T @ a
    np.testing.assert_allclose(linalg.solve(H, b[0, :3].tolist() + [1.0]), np.linalg.solve(H, [*b[0, :3], 1.0]),
                               rtol=1e-10)
    np.testing.assert_allclose(linalg.inverse(H), np.linalg.inv(H), rtol=1e-10)
    np.testing.assert_allclose(linalg.solve(H, b[:4]), np.linalg.solve(H, b[:4]), rtol=1e-10)
    assert linalg.frobenius(H) == pytest.approx(np.linalg.norm(H), rel=1e-14)


def test_solve_pivots_and_says_when_a_matrix_is_singular():
    A = np.array([[0.0, 2.0, 1.0], [1.0, 1.0, 0.0], [3.0, 0.0, 1.0]])  # a zero where elimination starts
    np.testing.assert_allclose(A @ linalg.solve(A, [1.0, 2.0, 3.0]), [1.0, 2.0, 3.0], atol=1e-14)
    tiny = np.array([[1e-20, 1.0], [1.0, 1.0]])  # without pivoting, 1 - 1e20 loses the answer
    np.testing.assert_allclose(linalg.solve(tiny, [1.0, 2.0]), np.linalg.solve(tiny, [1.0, 2.0]), rtol=1e-12)
    singular = np.array([[1.0, 2.0], [2.0, 4.0]])
    assert not np.all(np.isfinite(linalg.solve(singular, [1.0, 1.0])))
    assert not np.all(np.isfinite(linalg.inverse(np.zeros((3, 3)))))


def _kernel_calls(path: Path) -> list[str]:
    """``@``, ``.dot(...)`` and numpy's BLAS or LAPACK functions in a module, as 'line: what'."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult):
            found.append(f"{node.lineno}: @")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in KERNEL_CALLS:
            owner = ast.unparse(node.func.value)
            if owner in ("np", "np.linalg", "numpy", "numpy.linalg", "scipy.linalg") or node.func.attr == "dot":
                found.append(f"{node.lineno}: {owner}.{node.func.attr}")
        elif isinstance(node, ast.Call) and ast.unparse(node.func) == "np.linalg.norm":
            if not any(k.arg == "axis" for k in node.keywords):  # a whole array's norm is a BLAS dot
                found.append(f"{node.lineno}: np.linalg.norm without axis")
    return sorted(found, key=lambda f: int(f.split(":")[0]))


@pytest.mark.parametrize("module", DECIDING)
def test_where_the_calibration_decides_no_blas_or_lapack_kernel_sums(module):
    assert _kernel_calls(PACKAGE / module) == []


def test_the_check_finds_the_kernel_calls_it_looks_for(tmp_path):
    src = tmp_path / "m.py"
    src.write_text("import numpy as np\nH = J.T @ J\nx = np.linalg.solve(H, g)\ny = a.dot(b)\n"
                   "n = np.linalg.norm(H)\nm = np.linalg.norm(v, axis=-1)\nz = linalg.solve(H, g)\n")
    assert _kernel_calls(src) == ["2: @", "3: np.linalg.solve", "4: a.dot", "5: np.linalg.norm without axis"]
