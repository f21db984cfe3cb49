"""Registration onto the LiDAR BEV: known transforms, conventions, and pairs with nothing in common."""
import numpy as np
import pytest

from radar_lidar_calib.bev import BevGrid
from radar_lidar_calib.register import _MiCost, mi_register, mutual_information, phase_register, warp

GRID = BevGrid(300, 300, 0.5)


def _scene(seed):
    """Walls and poles as points in the LiDAR frame (m)."""
    rng = np.random.default_rng(seed)
    pts = []
    for _ in range(12):
        a, b = rng.uniform(-60, 60, 2), rng.uniform(-60, 60, 2)
        pts.append(a + np.linspace(0, 1, 400)[:, None] * (b - a))
    pts.append(rng.uniform(-60, 60, (40, 2)))
    return np.vstack(pts)


def _pair(x, y, yaw, seed=0):
    """LiDAR and radar images of one scene, the radar frame being T_lidar_radar = (x, y, yaw)."""
    p_lidar = _scene(seed)
    c, s = np.cos(yaw), np.sin(yaw)
    p_radar = (p_lidar - [x, y]) @ np.array([[c, -s], [s, c]])  # R^T (p - t)
    draw = lambda p: np.minimum(GRID.image_from_points(p, reduce="count"), 1.0)  # noqa: E731
    return draw(p_radar), draw(p_lidar)


def test_a_point_moves_as_the_convention_says():
    img = GRID.image_from_points(np.array([[10.25, 0.25]]), reduce="count")
    out = warp(img, GRID, 0.0, 0.0, np.pi / 2)  # p_lidar = R(90 deg) p_radar: (10, 0) -> (0, 10)
    r, c = np.unravel_index(np.argmax(out), out.shape)
    assert GRID.flat_index(np.array([[-0.25, 10.25]]))[0] == r * GRID.cols + c
    out = warp(img, GRID, 2.0, -3.0, 0.0)
    r, c = np.unravel_index(np.argmax(out), out.shape)
    assert GRID.flat_index(np.array([[12.25, -2.75]]))[0] == r * GRID.cols + c


@pytest.mark.parametrize("truth", [(1.23, -0.77, np.radians(17.3)), (0.204, 0.020, np.radians(-178.77)),
                                   (-2.6, 1.9, np.radians(95.0))])
def test_phase_then_mi_recover_a_known_transform_to_sub_pixel(truth):
    radar, lidar = _pair(*truth)
    coarse = phase_register(radar, lidar, GRID)  # any yaw: no initial guess
    assert abs(np.degrees(coarse.yaw - truth[2] + np.pi) % 360 - 180) < 0.5
    assert np.hypot(coarse.x - truth[0], coarse.y - truth[1]) < 0.5
    fine = mi_register(radar, lidar, GRID, start=(coarse.x, coarse.y, coarse.yaw))
    assert np.hypot(fine.x - truth[0], fine.y - truth[1]) < 0.1 * GRID.resolution * 2  # a fifth of a pixel
    assert abs(np.degrees(fine.yaw - truth[2] + np.pi) % 360 - 180) < 0.1
    assert np.all(np.isfinite(fine.std)) and np.all(fine.std < [0.5, 0.5, np.radians(2)])


def test_images_without_common_structure_score_low():
    radar, _ = _pair(1.0, 0.5, 0.3, seed=1)
    _, lidar = _pair(1.0, 0.5, 0.3, seed=2)  # another scene
    radar_same, lidar_same = _pair(1.0, 0.5, 0.3, seed=1)
    wrong = phase_register(radar, lidar, GRID)
    right = phase_register(radar_same, lidar_same, GRID)
    assert right.score > 0.5 and wrong.score < 0.25 and wrong.score < right.score / 3
    assert mutual_information(radar, lidar) < 0.5 * mutual_information(warp(radar_same, GRID, 1.0, 0.5, 0.3),
                                                                       lidar_same)


def test_mutual_information_basics():
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 1, (64, 64)).astype(np.float32)
    assert mutual_information(a, a, normalized=True) == pytest.approx(2.0)
    assert mutual_information(a, rng.uniform(0, 1, (64, 64)), normalized=True) < 1.2


def test_mutual_information_equals_the_definition_from_numpys_joint_histogram():
    rng = np.random.default_rng(3)
    a = rng.uniform(0, 1, (80, 90)).astype(np.float32)
    b = np.clip(0.7 * a + 0.3 * rng.uniform(0, 1, a.shape), 0, 1).astype(np.float32)
    b[0, 0], a[0, 1] = 1.0, 0.0  # the edges of the range fall in the last and first bins
    mask = rng.uniform(size=a.shape) < 0.6
    for m in (None, mask):
        aa, bb = (a, b) if m is None else (a[m], b[m])
        joint = np.histogram2d(np.minimum(aa.ravel() * 16, 15), np.minimum(bb.ravel() * 16, 15), bins=16,
                               range=[[0, 16], [0, 16]])[0]
        p = joint / joint.sum()
        pa, pb = p.sum(1), p.sum(0)
        want = sum(p[i, j] * np.log(p[i, j] / (pa[i] * pb[j])) for i in range(16) for j in range(16) if p[i, j] > 0)
        assert mutual_information(a, b, bins=16, mask=m) == pytest.approx(want, rel=1e-9)
    # the registration's cost: the moving image linearly binned (bin centres, 1/256 of a bin),
    # b's hard levels; from its definition with numpy
    grid = BevGrid(80, 90, 0.5)
    moved = warp(a, grid, 0.3, -0.7, 0.02).astype(np.float64)
    sub = np.floor(np.clip(moved * 16 - 0.5, 0, 15 - 1e-3) * 256)
    lower, f = (sub // 256).astype(int), (sub % 256 + 0.5) / 256
    lb = np.minimum(b * 16, 15).astype(int)
    joint = np.zeros((16, 16))
    np.add.at(joint, (lower, lb), 1 - f)
    np.add.at(joint, (lower + 1, lb), f)
    p = joint / joint.sum()
    pa, pb = p.sum(1), p.sum(0)
    h = {k: -np.sum(q[q > 0] * np.log(q[q > 0])) for k, q in (("a", pa), ("b", pb), ("ab", p))}
    want = {False: h["a"] + h["b"] - h["ab"], True: (h["a"] + h["b"]) / h["ab"]}
    for normalized in (False, True):
        assert _MiCost(a, b, grid, 16, normalized)((0.3, -0.7, 0.02)) == pytest.approx(-want[normalized], rel=1e-6)
    assert want[False] != pytest.approx(mutual_information(warp(a, grid, 0.3, -0.7, 0.02), b, 16), rel=0.01)


@pytest.fixture(scope="module")
def street_pairs():
    """(deskewed BEV pairs of a simulated 6 s street canyon, the truth, the grid, the shipped
    CycleGAN)."""
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
    from radar_lidar_calib.datasets.sources import simulation_samples
    from radar_lidar_calib.pipeline import Calibrator
    from radar_lidar_calib.transforms import planar
    from radar_lidar_calib.translate import make_translator

    sim = Simulation(SimConfig(scene="street_canyon", duration=6.0, seed=21))
    truth = np.array(planar(sim.rig.T_lidar_radar))
    params = {**defaults(), **sim.parameters(), "calibration.initial_guess": truth.tolist()}
    grid = BevGrid.from_params(params)
    translator = make_translator("cyclegan", grid)
    cal = Calibrator(params, translator, "mi", keep_pairs=100)
    cal.process = lambda pair: cal.take(pair, *truth, 1.0)  # only the deskewed BEV pairs are wanted here
    for sensor, sample in simulation_samples(sim, pairable_only=0.05):
        cal.add(sensor, sample)
    cal.flush()
    assert len(cal.last_pairs) >= 18
    return [p for p, _ in cal.last_pairs], truth, grid, translator


def test_mi_on_simulated_translated_pairs_is_not_pulled_to_whole_pixels(street_pairs):
    """The street canyon's x (0.204 m = 0.41 px past a whole pixel) through the shipped CycleGAN:
    on the sharp images the MI of the interpolated radar peaks at whole-pixel shifts and the pairs
    split between the pixels either side (a -13 cm median); the slight blur of the last pass
    removes the pull."""
    pairs, truth, grid, translator = street_pairs
    start = truth + [0.3, -0.2, np.radians(1.0)]
    errors = {}
    for blur in ((1.5, 0.75), (1.5, 0.0)):
        found = [mi_register(translator(p.radar_bev), p.lidar_bev, grid, start=start, window=(1.5, 1.5, 0.05),
                             blur=blur) for p in pairs]
        errors[blur] = np.array([[r.x, r.y] for r in found]) - truth[:2]

    def on_whole_pixels(e):  # the share of pairs whose x lies within an eighth of a pixel of a whole pixel
        frac = (e[:, 0] + truth[0]) / grid.resolution % 1.0
        return np.mean(np.minimum(frac, 1 - frac) < 0.125)

    new, sharp = errors[(1.5, 0.75)], errors[(1.5, 0.0)]
    assert on_whole_pixels(sharp) > 0.3 > 0.15 > on_whole_pixels(new), (on_whole_pixels(sharp), on_whole_pixels(new))
    assert abs(np.median(new[:, 0])) < 0.05 < abs(np.median(sharp[:, 0])), (np.median(new, 0), np.median(sharp, 0))
    assert np.std(new[:, 0]) < 0.129  # below the paper's per-pair std in x


def test_mi_registration_does_not_hang_on_the_last_bits_of_its_start(street_pairs):
    """The cost is continuous in the pose, so a start moved by 0.1 mm (or a warp that differs in its
    last bits, as OpenCV's does with its thread count) moves a registration by millimetres: here a
    median 0.7 cm. With hard histogram bins the cost is a staircase: the same pairs moved a median
    6.3 cm (p90 12 cm), as much as their spread about the truth."""
    pairs, truth, grid, _ = street_pairs
    rng = np.random.default_rng(5)
    moved = []
    for p in pairs:
        start = truth + [0.2, -0.15, np.radians(0.5)]
        a, b = (mi_register(p.radar_bev, p.lidar_bev, grid, start=s, window=(1.5, 1.5, 0.05))
                for s in (start, start + rng.normal(0, 1e-4, 3) * [1, 1, 0.01]))
        moved.append(np.hypot(a.x - b.x, a.y - b.y))
    assert np.median(moved) < 0.015 and np.percentile(moved, 75) < 0.03, np.round(moved, 3)  # here 0.7, 1.1 cm


def test_mi_bins_limits_and_the_search_stays_in_its_window():
    radar, lidar = _pair(1.23, -0.77, np.radians(17.3))
    for bins in (2, 256):
        assert mutual_information(radar, lidar, bins=bins) > 0
    for bins in (1, 257):
        with pytest.raises(ValueError, match="2 .. 256"):
            mutual_information(radar, lidar, bins=bins)
    # the truth 1.5 m and 3 deg outside the window around the start: the search stops at its edge
    start, window = np.array([1.23 + 2.5, -0.77, np.radians(17.3 + 4.0)]), np.array([1.0, 1.0, np.radians(1.0)])
    r = mi_register(radar, lidar, GRID, start=start, window=window)
    assert np.all(np.abs([r.x, r.y, r.yaw] - start) <= window + 1e-9)
    assert r.x - start[0] < -0.9 and r.yaw - start[2] < -np.radians(0.9)  # pulled to the edge nearest the truth


def test_mi_registration_reads_images_as_clipped_to_0_1():
    """Float BEVs may hold intensities above 1 or below 0 (32FC1): registration clips both to
    [0, 1] first, so the result is that of the clipped images."""
    radar, lidar = _pair(1.23, -0.77, np.radians(17.3))
    rng = np.random.default_rng(3)
    loud_radar = radar * rng.uniform(1.0, 6.0, radar.shape).astype(np.float32) - 0.5 * (radar == 0)
    loud_lidar = lidar * rng.uniform(1.0, 6.0, lidar.shape).astype(np.float32) - 0.5 * (lidar == 0)
    start = (1.0, -0.5, np.radians(17.0))
    a = mi_register(loud_radar, loud_lidar, GRID, start=start)
    b = mi_register(np.clip(loud_radar, 0, 1), np.clip(loud_lidar, 0, 1), GRID, start=start)
    assert (a.x, a.y, a.yaw, a.score) == (b.x, b.y, b.yaw, b.score)


def test_the_registration_score_is_the_pearson_correlation():
    from radar_lidar_calib.register import ncc

    rng = np.random.default_rng(4)
    a = rng.uniform(2, 3, (40, 50)).astype(np.float32)  # far from zero mean: the centring matters
    b = (0.5 * a + rng.normal(0, 0.2, a.shape) + 7).astype(np.float32)
    assert ncc(a, b) == pytest.approx(np.corrcoef(a.ravel(), b.ravel())[0, 1], rel=1e-6)
    assert ncc(a, np.full_like(a, 3.0)) == 0.0  # nothing to correlate with


def _counted_phase_correlations(monkeypatch):
    import radar_lidar_calib.register as register

    calls = []
    real = register.cv2.phaseCorrelate
    monkeypatch.setattr(register.cv2, "phaseCorrelate", lambda *a: calls.append(1) or real(*a))
    return calls


def _searched(pairs, truth, monkeypatch):
    """Per pair, the yaw error (deg) of the azimuth and exhaustive full-circle searches, and the
    phase correlations each took (on average)."""
    calls = _counted_phase_correlations(monkeypatch)
    err, cost = {"azimuth": [], "exhaustive": []}, {}
    for search in err:
        del calls[:]
        for (radar, lidar), yaw in zip(pairs, truth):
            reg = phase_register(radar, lidar, GRID, search=search)
            err[search].append(np.degrees(np.angle(np.exp(1j * (reg.yaw - yaw)))))
        cost[search] = len(calls) / len(pairs)
    return {k: np.abs(v) for k, v in err.items()}, cost


def test_phase_correlation_within_a_mountings_reach_takes_the_near_peak_of_a_place_that_repeats():
    """The LiDAR image holds the radar's scene twice: 1.5 m away, and brighter 20 m along (the
    next stretch of a road of regular poles). Unbounded, phase correlation takes the brighter far
    peak; with ``max_shift`` 11.5 m the near one, as precisely as OpenCV's own (0.02 px), and the
    shift search agrees with ``cv2.phaseCorrelate`` wherever its peak lies within the bound."""
    import cv2

    from radar_lidar_calib.register import _hanning, _spectrum, bounded_shift

    rng = np.random.default_rng(8)
    radar = np.zeros(GRID.shape, np.float32)
    radar[rng.integers(60, 240, 250), rng.integers(60, 240, 250)] = 1.0
    radar = cv2.GaussianBlur(radar, (0, 0), 1.0)
    near, far = (1.0, -1.5), (20.0, 0.5)  # (x, y) m
    lidar = warp(radar, GRID, *near, 0.3) + 1.6 * warp(radar, GRID, *far, 0.3)
    free = phase_register(radar, lidar, GRID, yaw_center=0.3, yaw_window=np.radians(4))
    bounded = phase_register(radar, lidar, GRID, yaw_center=0.3, yaw_window=np.radians(4), max_shift=11.5)
    assert np.allclose([free.x, free.y], far, atol=0.1), free
    assert np.allclose([bounded.x, bounded.y, bounded.yaw], [*near, 0.3], atol=[0.1, 0.1, np.radians(0.3)]), bounded
    window = _hanning(*GRID.shape)
    for shift in [(3.3, -2.6), (-5.2, 7.7), (-19.6, 19.4)]:  # px
        moved = cv2.warpAffine(radar, np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]]]), GRID.shape[::-1])
        expected, _ = cv2.phaseCorrelate(radar, moved, window)
        got = bounded_shift(_spectrum(radar, window), _spectrum(moved, window), 23)
        assert np.allclose(got, expected, atol=0.02), (shift, got, expected)


def test_the_azimuth_correlation_reads_no_memory_it_did_not_write(monkeypatch):
    """The polar resampling writes every cell it returns: with its output memory NaN beforehand
    (as memory reused from the heap may be), the correlation is finite and the same as with zeroed
    memory. The outermost ring's samples at 0 and 90 deg need a neighbour beyond the image; left
    unwritten they once sent the full-circle yaw search 135 deg off in about 1 process of 20."""
    import radar_lidar_calib.register as register

    real = register.cv2.warpPolar
    rng = np.random.default_rng(3)
    radar = rng.random(GRID.shape).astype(np.float32)  # structure out to the image's edges
    lidar = np.roll(radar, (2, -3), axis=(0, 1))
    results = []
    for fill in (0.0, np.nan):
        monkeypatch.setattr(register.cv2, "warpPolar", lambda src, dsize, *a, fill=fill: real(
            src, dsize, *a, dst=np.full(dsize[::-1], fill, np.float32)))
        results.append(register.azimuth_correlation(radar, lidar, GRID))
    assert np.all(np.isfinite(results[1]))
    np.testing.assert_array_equal(results[0], results[1])


@pytest.mark.parametrize("scene,rig", [("street_canyon", "mulran"), ("parking_lot", "large_offset"),
                                       ("feature_poor_road", "sideways")])
def test_the_azimuth_search_is_as_accurate_as_the_exhaustive_one_at_a_tenth_of_the_cost(scene, rig, monkeypatch):
    """A full-circle yaw search from the azimuth correlation's candidates, on simulated pairs of
    three rigs (a radar behind, 3 m beside and 90 deg to the LiDAR): the yaw as close to the truth
    as every-2-deg phase correlation finds it, with about 15 phase correlations instead of 186."""
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
    from radar_lidar_calib.datasets.sources import simulation_samples
    from radar_lidar_calib.pipeline import Calibrator
    from radar_lidar_calib.transforms import planar

    sim = Simulation(SimConfig(scene=scene, duration=3.0, seed=5, rig=rig))
    cal = Calibrator({**defaults(), **sim.parameters()}, None, "phase", keep_pairs=8)
    for sensor, sample in simulation_samples(sim, pairable_only=0.05):
        cal.add(sensor, sample)
    pairs = [(p.radar_bev, p.lidar_bev) for p, _ in cal.last_pairs]
    assert len(pairs) >= 5
    err, cost = _searched(pairs, [planar(sim.rig.T_lidar_radar)[2]] * len(pairs), monkeypatch)
    ok = err["exhaustive"] < 5  # pairs the exhaustive search gets (a feature-poor road flips one)
    assert ok.sum() >= len(pairs) - 1
    assert np.all(err["azimuth"][ok] < err["exhaustive"][ok] + 0.5), err
    assert np.median(err["azimuth"]) < np.median(err["exhaustive"]) + 0.1, err
    assert cost["exhaustive"] >= 180 and cost["azimuth"] <= 20, cost


def test_the_azimuth_search_holds_on_a_road_of_sparse_poles():
    """The last 6 pairs of a 2.5 s country road (rig 90 deg to the LiDAR): at the right yaw,
    unbounded phase correlation's peak flips from one degree to the next to a shift 21 m along,
    which sent a search 179 deg off. Bounded as a calibration bounds it, every pair's yaw is within
    2 deg of the truth."""
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.datasets.simulator import SimConfig, Simulation
    from radar_lidar_calib.datasets.sources import simulation_samples
    from radar_lidar_calib.pipeline import Calibrator
    from radar_lidar_calib.transforms import planar

    sim = Simulation(SimConfig(scene="feature_poor_road", duration=2.5, seed=5, rig="sideways"))
    params = {**defaults(), **sim.parameters()}
    cal = Calibrator(params, None, "phase", keep_pairs=6)
    for sensor, sample in simulation_samples(sim, pairable_only=0.05):
        cal.add(sensor, sample)
    cal.flush()
    truth = planar(sim.rig.T_lidar_radar)[2]
    reach = params["calibration.max_lever_arm"] + params["calibration.search_window"]
    err = [abs(np.degrees(np.angle(np.exp(1j * (phase_register(p.radar_bev, p.lidar_bev, GRID, max_shift=reach).yaw
                                                - truth))))) for p, _ in cal.last_pairs]
    assert len(err) == 6 and max(err) < 2.0, err


def test_the_azimuth_search_on_real_radar_and_lidar_and_on_turned_oxford_scans(samples, monkeypatch):
    """RADIATE (a real Navtech and HDL-32E): per pair, the azimuth search's yaw is as close to the
    drive's calibrated yaw (raw radar, MI, every pair) as the exhaustive search's, at a tenth of
    the phase correlations, and within 3 deg bounded as a calibration bounds it (there one pair's
    best candidate scores below another's until both have climbed: from the best alone it lands
    148 deg off); Oxford: a scan registered onto the next one turned by a known yaw
    (their own motion is under a degree) lands on that yaw, through any angle."""
    from radar_lidar_calib.bev import BevGrid
    from radar_lidar_calib.config import defaults
    from radar_lidar_calib.datasets.radiate import PARAMETERS
    from radar_lidar_calib.datasets.sources import recording_samples
    from radar_lidar_calib.pipeline import Calibrator
    from radar_lidar_calib.radar import polar_to_bev, read_radar_png

    if not samples.get("radiate") or len(samples.get("oxford", [])) < 4:
        pytest.skip("no RADIATE or Oxford sample in ../shared/data")
    params = {**defaults(), **PARAMETERS}
    assert BevGrid.from_params(params) == GRID
    cal = Calibrator(params, None, "mi", keep_pairs=100)  # every pair
    for sensor, sample in recording_samples(samples["radiate"][0], params):
        cal.add(sensor, sample)
    cal.flush()
    reference = cal.result()["yaw"]
    pairs = [(p.radar_bev, p.lidar_bev) for p, _ in cal.last_pairs]
    assert len(pairs) >= 12 and np.isfinite(reference)
    err, cost = _searched(pairs, [reference] * len(pairs), monkeypatch)
    assert np.median(err["azimuth"]) < np.median(err["exhaustive"]) + 0.2 and err["azimuth"].max() < 3.0, err
    assert cost["exhaustive"] >= 180 and cost["azimuth"] <= 20, cost
    reach = params["calibration.max_lever_arm"] + params["calibration.search_window"]
    bounded = [abs(np.degrees(np.angle(np.exp(1j * (phase_register(r, l, GRID, max_shift=reach).yaw - reference)))))
               for r, l in pairs]
    assert max(bounded) < 3.0, bounded
    # Oxford: scan k onto scan k + 1 turned by a known yaw
    files = samples["oxford"][:4]
    grid = BevGrid(300, 300, 0.5)
    bevs = [polar_to_bev(read_radar_png(f), grid, "forward") for f in files]
    for k, turn in enumerate(np.radians([37.0, -121.0, 178.0])):
        lidar_like = warp(bevs[k + 1], grid, 0.0, 0.0, turn)
        reg = phase_register(bevs[k], lidar_like, grid)
        exhaustive = phase_register(bevs[k], lidar_like, grid, search="exhaustive")
        assert abs(np.degrees(np.angle(np.exp(1j * (reg.yaw - exhaustive.yaw))))) < 1.0, (k, reg, exhaustive)
        assert reg.score > 0.98 * exhaustive.score, (k, reg, exhaustive)
        assert abs(np.degrees(np.angle(np.exp(1j * (reg.yaw - turn))))) < 3.0, (k, reg)  # and their own motion, small


@pytest.mark.parametrize("search", ["azimuth", "exhaustive"])
def test_a_search_around_a_start_across_the_seam_at_180_deg(search):
    """A start at +179 deg for a yaw of -178.77 deg (4.2 deg apart across +-180): the window's
    candidates, climb and refinement do not wrap apart from its centre."""
    truth = (0.204, 0.020, np.radians(-178.77))
    radar, lidar = _pair(*truth)
    reg = phase_register(radar, lidar, GRID, yaw_center=np.radians(179.0), yaw_window=np.radians(10), search=search)
    assert abs(np.degrees(np.angle(np.exp(1j * (reg.yaw - truth[2]))))) < 0.5, np.degrees(reg.yaw)
    assert np.hypot(reg.x - truth[0], reg.y - truth[1]) < 0.5


def _another_processor(monkeypatch):
    """Another processor's last bits: its float32 DFT moves the azimuth correlation and phase
    correlation's shifts (by 1e-7 of the one, 1e-7 px: the size measured between processors with
    and without AVX-512), its ``log`` the MI cost (by 1e-15 of it)."""
    from radar_lidar_calib import register

    rng = np.random.default_rng(9)
    correlation, shift, entropy = register.azimuth_correlation, register.bounded_shift, register._entropy
    monkeypatch.setattr(register, "azimuth_correlation",
                        lambda *a: correlation(*a) * (1 + 1e-7 * rng.standard_normal(register.AZIMUTH_BINS)))
    monkeypatch.setattr(register, "bounded_shift", lambda *a: tuple(v + 1e-7 * rng.standard_normal() for v in shift(*a)))
    monkeypatch.setattr(register, "_entropy", lambda p: entropy(p) * (1 + 1e-15))


def test_a_registration_is_the_same_bits_with_another_processors_last_bits(street_pairs, monkeypatch):
    """The poses an image is resampled at are snapped and the MI cost rounded (register.snap): with
    another processor's last bits every registration, a full-circle search and one around a start,
    comes out the same to the bit. Without, the MI's start moves by those bits and its optimiser
    ends elsewhere on the cost's steps (the warp's 1/32 px interpolation table): centimetres."""
    from radar_lidar_calib.pipeline import register_pair, Start

    pairs, truth, grid, _ = street_pairs
    starts = (None, Start(*(truth + [0.2, -0.15, np.radians(0.5)])))

    def registrations():
        return [register_pair(lambda bev: bev, grid, "mi", (1.5, 1.5, np.radians(3.0)), np.pi, p.radar_bev,
                              p.lidar_bev, s, max_shift=11.5)[:4] for p in pairs[:8] for s in starts]

    here = registrations()
    _another_processor(monkeypatch)
    assert registrations() == here
