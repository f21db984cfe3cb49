"""The translator guard: a learned translation that destroyed the radar's structure is caught per
pair, registered on the raw radar instead, counted, and a model that fails on most pairs is told."""
import numpy as np
import pytest
import torch

from radar_lidar_calib.bev import BevGrid
from radar_lidar_calib.config import defaults
from radar_lidar_calib.guard import lit_fraction, MIN_LIT, misfit_advice, poses_agree, translation_kept
from radar_lidar_calib.pipeline import Calibrator, register_pair
from radar_lidar_calib.translate import export_translator, load_translator

GRID = BevGrid(300, 300, 0.5)
WINDOW = (1.5, 1.5, np.radians(3.0))


class Mirror(torch.nn.Module):
    """A 'translator' that keeps every return but mirrors the scene left to right."""

    def forward(self, x):
        return torch.flip(x, [3])


class Blank(torch.nn.Module):
    def forward(self, x):
        return torch.zeros_like(x)


def _model(module, tmp_path, name):
    path = export_translator(module, tmp_path / f"{name}.pt", {"grid": {"rows": 300, "cols": 300, "resolution": 0.5}})
    return load_translator(path, GRID)


@pytest.fixture(scope="module")
def drive():
    """Deskewed BEV pairs of a held-out simulated drive and its truth."""
    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
    from radar_lidar_calib.datasets.sources import feed, simulation_samples
    from radar_lidar_calib.frontend import MotionFrontEnd
    from radar_lidar_calib.transforms import planar

    sim = Simulation(SimConfig(scene="street_canyon", duration=3.0, seed=23))
    truth = tuple(float(v) for v in planar(sim.rig.T_lidar_radar))
    params = {**defaults(), **sim.parameters()}
    pairs = list(feed(MotionFrontEnd(params, truth), simulation_samples(sim)))
    assert len(pairs) >= 8
    return pairs, truth, params


def _error(reg, truth):
    return np.hypot(reg.x - truth[0], reg.y - truth[1]), abs(np.degrees(np.angle(np.exp(1j * (reg.yaw - truth[2])))))


def test_the_rules():
    assert lit_fraction(np.zeros((10, 10))) == 0 and lit_fraction(np.eye(10)) == pytest.approx(0.1)
    assert poses_agree((0, 0, 0), (0.95, 0, np.radians(1.4)), 0.5) and not poses_agree((0, 0, 0), (1.05, 0, 0), 0.5)
    assert poses_agree((0, 0, 0), (1.9, 0, 0), 1.0) and not poses_agree((0, 0, 0), (0, 0, np.radians(1.6)), 0.5)
    assert not poses_agree((0, 0, np.pi - 0.01), (0, 0, -np.pi + 0.1), 0.5)
    assert poses_agree((0, 0, np.pi - 0.01), (0, 0, -np.pi + 0.01), 0.5)
    assert misfit_advice(15, 15) == ""  # too few pairs tell
    assert misfit_advice(8, 16) == "" and "self-train" in misfit_advice(9, 16)


def test_a_mirrored_translation_falls_back_to_the_raw_radar(drive, tmp_path):
    pairs, truth, _ = drive
    mirror = _model(Mirror(), tmp_path, "mirror")
    start = (truth[0] + 0.3, truth[1] - 0.3, truth[2] + np.radians(1.0))
    for pair in pairs[:3]:
        unguarded = register_pair(mirror, GRID, "mi", WINDOW, np.pi, pair.radar_bev, pair.lidar_bev, None)
        guarded = register_pair(mirror, GRID, "mi", WINDOW, np.pi, pair.radar_bev, pair.lidar_bev, None, guard=True)
        assert not unguarded.fallback and max(_error(unguarded, truth)[0], _error(unguarded, truth)[1]) > 3
        assert guarded.fallback and guarded.radar is not None and np.array_equal(guarded.radar, pair.radar_bev)
        assert _error(guarded, truth)[0] < 0.5 and _error(guarded, truth)[1] < 0.5
        # around a start (after the bootstrap) too
        around = register_pair(mirror, GRID, "mi", WINDOW, np.pi, pair.radar_bev, pair.lidar_bev, start, guard=True)
        assert around.fallback and _error(around, truth)[0] < 0.5


def test_an_empty_translation_falls_back_and_a_faithful_one_stays(drive, tmp_path):
    pairs, truth, _ = drive
    blank = _model(Blank(), tmp_path, "blank")
    pair = pairs[0]
    reg = register_pair(blank, GRID, "mi", WINDOW, np.pi, pair.radar_bev, pair.lidar_bev, None, guard=True)
    assert reg.fallback and _error(reg, truth)[0] < 0.5
    # the shipped generator on simulated radar keeps the structure: no fallback
    from radar_lidar_calib.translate import make_translator

    shipped = make_translator("cyclegan", GRID)
    kept = [register_pair(shipped, GRID, "mi", WINDOW, np.pi, p.radar_bev, p.lidar_bev, None, guard=True)
            for p in pairs[:4]]
    assert sum(r.fallback for r in kept) <= 1
    assert all(_error(r, truth)[0] < 0.5 for r in kept if not r.fallback)


def test_the_translated_pose_stands_when_the_raw_radar_prefers_it(drive):
    """Where the two poses disagree the raw radar is asked, not trusted: a raw coarse pose 4 m off
    loses against a translated pose at the truth."""
    pairs, truth, _ = drive
    p = pairs[1]
    off = (truth[0] + 4.0, truth[1], truth[2])
    assert translation_kept(p.radar_bev, truth, off, p.radar_bev, p.lidar_bev, GRID)
    assert not translation_kept(p.radar_bev, off, truth, p.radar_bev, p.lidar_bev, GRID)
    assert not translation_kept(np.zeros_like(p.radar_bev), truth, truth, p.radar_bev, p.lidar_bev, GRID)
    assert MIN_LIT > 0


def test_the_calibrator_counts_the_fallbacks_and_tells_a_misfit_once(drive, tmp_path):
    pairs, truth, params = drive
    mirror = _model(Mirror(), tmp_path, "mirror")
    cal = Calibrator({**params, "calibration.initial_guess": list(truth)}, mirror, "phase")
    assert cal.guard
    for p in pairs[:8] * 2:
        cal.process(p)
    r = cal.result()
    assert r["translator_fallbacks"] == r["translator_guarded"] == 16
    assert "does not fit this radar" in r["advice"] and "self-train" in r["advice"]
    assert "does not fit" in cal.misfit_once() and cal.misfit_once() == ""
    assert abs(r["x"] - truth[0]) < 0.5 and abs(r["y"] - truth[1]) < 0.5  # the raw radar's estimate stands
    # the counts survive a restart
    again = Calibrator({**params, "calibration.initial_guess": list(truth)}, mirror, "phase")
    again.restore(cal.state())
    assert again.result()["translator_fallbacks"] == 16
    # off, and for filters and the raw radar, there is no guard
    assert not Calibrator({**params, "calibration.translator_guard": False}, mirror).guard
    assert not Calibrator(params).guard and Calibrator(params).result()["translator_fallbacks"] == 0


class Speckled(torch.nn.Module):
    """A 'translator' that keeps the scene where it is but buries it in fixed speckle: its
    registration lands right and scores low."""

    def forward(self, x):
        g = torch.Generator().manual_seed(5)
        return (0.5 * x + torch.rand(x.shape, generator=g) ** 8).clamp(0, 1)


def test_a_translation_under_the_score_floor_falls_back_where_the_raw_radar_reaches_it(drive, tmp_path):
    """A pair the statistics would drop for its translation's score is registered on the raw radar
    when the raw radar scores above the floor (and is kept as it is otherwise)."""
    pairs, truth, _ = drive
    noisy = _model(Speckled(), tmp_path, "speckled")
    pair = pairs[2]
    args = (GRID, "mi", WINDOW, np.pi, pair.radar_bev, pair.lidar_bev, None)
    low = register_pair(noisy, *args, guard=True)
    raw = register_pair(lambda b: b, *args)
    assert not low.fallback and low.score < 0.5 * raw.score and _error(low, truth)[0] < 1.0
    floor = 0.5 * (low.score + raw.score)
    back = register_pair(noisy, *args, guard=True, min_score=floor)
    assert back.fallback and back.score == pytest.approx(raw.score) and np.array_equal(back.radar, pair.radar_bev)
    assert _error(back, truth)[0] < 0.5
    # the raw radar cannot reach the floor either: nothing to gain, the translation stays
    assert not register_pair(noisy, *args, guard=True, min_score=2 * raw.score).fallback
    assert not register_pair(noisy, *args, min_score=floor).fallback  # unguarded
