"""The mutation table of docs/validation.md: each line broken by hand, and the test that must catch it.

Each row breaks one line of the package in a copy of the working tree and runs the test named
for it; the break is caught when that test fails. The unbroken copy is run first: its tests must
pass. Prints the table (markdown) and exits 1 if any break went uncaught.

    .venv/bin/python bench/mutation_table.py [--only NAME ...]
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]

# (name, file, the line as it is, the broken line, the test that must fail)
MUTATIONS = [
    ("CLI calibrate writes x = y = yaw = 0", "radar_lidar_calib/cli.py",
     "    result = cal.result()\n    if not result[\"deskew_modes\"]",
     "    result = {**cal.result(), \"x\": 0.0, \"y\": 0.0, \"yaw\": 0.0}\n    if not result[\"deskew_modes\"]",
     "test/test_pipeline.py::test_the_bootstrap_finds_the_mounting_and_the_deskewed_pairs_the_extrinsic"),
    ("the shipped translator returns zeros", "radar_lidar_calib/translate.py",
     "        return y[0, 0].float().cpu().numpy().clip(0, 1)",
     "        return np.zeros_like(y[0, 0].float().cpu().numpy())",
     "test/test_translate.py::test_the_shipped_generator_turns_radar_into_the_lidar_image"),
    ("PointCloud2: the data-size check deleted", "radar_lidar_calib/lidar.py",
     "    if data.size < row_step * height:", "    if False:",
     "test/test_fuzz.py::test_pointcloud2_decoding_of_plausible_and_perturbed_clouds"),
    ("PointCloud2: point times on another clock accepted", "radar_lidar_calib/datasets/sources.py",
     "        if far > MAX_POINT_TIME_OFFSET:", "        if False:",
     "test/test_fuzz.py::test_pointcloud2_decoding_of_plausible_and_perturbed_clouds"),
    ("PointCloud2: non-finite points kept", "radar_lidar_calib/datasets/sources.py",
     "        if not ok.all():\n            self.dropped_points", "        if False:\n            self.dropped_points",
     "test/test_fuzz.py::test_pointcloud2_decoding_of_plausible_and_perturbed_clouds"),
    ("Navtech: metadata times need not increase", "radar_lidar_calib/radar.py",
     "    if raw.size > 1 and not np.all(diffs > 0):", "    if False:",
     "test/test_fuzz.py::test_navtech_radar_decoding_of_plausible_and_perturbed_scans"),
    ("Navtech: encoder counts past the encoder's size accepted", "radar_lidar_calib/radar.py",
     "    if encoder.size and (encoder.min() < 0 or encoder.max() >= encoder_size):", "    if False:",
     "test/test_fuzz.py::test_navtech_radar_decoding_of_plausible_and_perturbed_scans"),
    ("Navtech: the encoder's wrap not unwrapped", "radar_lidar_calib/radar.py",
     "    return encoder + encoder_size * np.concatenate([[0], np.cumsum(wraps)])", "    return encoder",
     "test/test_fuzz.py::test_navtech_radar_decoding_of_plausible_and_perturbed_scans"),
    ("Navtech: times read as µs only", "radar_lidar_calib/radar.py",
     "    for unit in (1e-6, 1e-9):", "    for unit in (1e-6,):",
     "test/test_fuzz.py::test_navtech_radar_decoding_of_plausible_and_perturbed_scans"),
    ("IMU: a NaN accepted", "radar_lidar_calib/datasets/sources.py",
     "            if not np.all(np.isfinite(v)):\n                raise DecodeError(topic, field,",
     "            if False:\n                raise DecodeError(topic, field,",
     "test/test_fuzz.py::test_imu_decoding_accepts_only_finite_samples_within_the_limits"),
    ("IMU: the range limit not applied", "radar_lidar_calib/datasets/sources.py",
     "            if np.abs(v).max() > limit:", "            if False:",
     "test/test_fuzz.py::test_imu_decoding_accepts_only_finite_samples_within_the_limits"),
    ("odometry: a non-unit quaternion accepted", "radar_lidar_calib/datasets/sources.py",
     "    return np.isfinite(norm) & (norm > 0.5) & (norm < 2.0)",
     "    return np.isfinite(norm)",
     "test/test_fuzz.py::test_odometry_decoding_accepts_only_finite_rigid_poses"),
    ("converged: the motion counted from the offset column", "radar_lidar_calib/statistics.py",
     "float(np.mean(np.isfinite(self._values[: self._fitted, 5])))",
     "float(np.mean(np.isfinite(self._values[: self._fitted, 6])))",
     "test/test_statistics.py::test_converged_needs_the_motion_when_asked_and_exactly_min_pairs"),
    ("converged: one pair more than min_pairs needed", "radar_lidar_calib/statistics.py",
     "rest = bool(self._fitted >= c.min_pairs and", "rest = bool(self._fitted > c.min_pairs and",
     "test/test_statistics.py::test_converged_needs_the_motion_when_asked_and_exactly_min_pairs"),
    ("converged: x's drift read from y", "radar_lidar_calib/statistics.py",
     "np.ptp(recent[:, 0]), np.ptp(recent[:, 1]),", "np.ptp(recent[:, 1]), np.ptp(recent[:, 1]),",
     "test/test_statistics.py::test_converged_needs_the_last_estimates_to_agree_on_every_axis"),
    ("the window read around minus the prior's centre", "radar_lidar_calib/statistics.py",
     "abs(tau - c.time_offset) <= c.time_offset_window", "abs(tau + c.time_offset) <= c.time_offset_window",
     "test/test_statistics.py::test_an_offset_in_window_is_read_around_its_prior_centre"),
    ("the offset's prior pushes away from its centre", "radar_lidar_calib/statistics.py",
     "            g[3] += (tau0 - theta[3]) / prior_var", "            g[3] -= (tau0 - theta[3]) / prior_var",
     "test/test_statistics.py::test_the_offsets_prior_pulls_a_weakly_told_offset_toward_its_centre"),
    ("the offset's column of the Jacobian: the speed's sign flipped", "radar_lidar_calib/statistics.py",
     "J[:, 0, 3], J[:, 1, 3], J[:, 2, 3] = wz * y - vx,", "J[:, 0, 3], J[:, 1, 3], J[:, 2, 3] = wz * y + vx,",
     "test/test_statistics.py::test_the_standard_errors_are_the_estimates_own_scatter"),
    ("Newey-West without its first lag", "radar_lidar_calib/statistics.py",
     "    for lag in range(1, min(lags, len(u) - 1) + 1):", "    for lag in range(2, min(lags, len(u) - 1) + 1):",
     "test/test_statistics.py::test_the_standard_errors_are_the_estimates_own_scatter"),
    ("an identical twist in every pair called observable", "radar_lidar_calib/statistics.py",
     "        if told > 1e-9 * H[3, 3] and data_only", "        if data_only",
     "test/test_statistics.py::test_an_unobservable_offset_carries_its_window_into_the_along_track_axis"),
    ("the residual scale not the MAD of a normal", "radar_lidar_calib/statistics.py",
     "scale = np.maximum(1.4826 * np.median(", "scale = np.maximum(2.4826 * np.median(",
     "test/test_statistics.py::test_the_standard_errors_are_the_estimates_own_scatter"),
    ("the floors subtracted", "radar_lidar_calib/statistics.py",
     "    cov[:3, :3] += np.diag(se_floor(", "    cov[:3, :3] -= np.diag(se_floor(",
     "test/test_statistics.py::test_the_floors_are_added_in_quadrature"),
    ("the registration score not centred", "radar_lidar_calib/register.py",
     "    a = a - a.dtype.type(a.mean(dtype=np.float64))", "    a = a + a.dtype.type(a.mean(dtype=np.float64))",
     "test/test_register.py::test_the_registration_score_is_the_pearson_correlation"),
    ("PCD: an ascii row of the wrong width read", "radar_lidar_calib/lidar.py",
     "        if table.size and table.shape[1] != sum(widths):", "        if False:",
     "test/test_fuzz.py::test_pcd_files_decode_to_what_was_written_or_one_error"),
    ("benchmark: a constant x in the error", "radar_lidar_calib/calibration_benchmark.py",
     "               result[\"x\"] - truth[0], result[\"y\"] - truth[1],",
     "               0.2 - truth[0], result[\"y\"] - truth[1],",
     "test/test_pipeline.py::test_benchmark_calibration_rows_against_the_ground_truth"),
    ("benchmark: the deskew-off rows deskewed", "radar_lidar_calib/calibration_benchmark.py",
     "                    p = {**params, \"deskew.enabled\": bool(on)}", "                    p = {**params}",
     "test/test_pipeline.py::test_benchmark_calibration_rows_against_the_ground_truth"),
    ("benchmark: deskewing turned off", "radar_lidar_calib/calibration_benchmark.py",
     "                    p = {**params, \"deskew.enabled\": bool(on)}",
     "                    p = {**params, \"deskew.enabled\": False}",
     "test/test_pipeline.py::test_benchmark_calibration_rows_against_the_ground_truth"),
    ("IMU-only windows deskew nothing", "radar_lidar_calib/trajectory.py",
     "            return Window(BSpline(poses), \"imu\")", "            return Window(None, \"imu\")",
     "test/test_deskew.py::test_imu_only_deskews_the_turn_of_a_curve"),
    ("LiDAR deskewed to its own start, not the radar's stamp", "radar_lidar_calib/frontend.py",
     "self.grid, self.style, t_true,\n", "self.grid, self.style, float(lt.min()),\n",
     "test/test_pairing.py::test_a_late_radar_is_paired_at_its_data_time_once_its_lateness_is_compensated"),
    ("the pair drawn at the stamp, not the radar data's time", "radar_lidar_calib/frontend.py",
     "        t_true = t_c - self.time_offset", "        t_true = t_c",
     "test/test_pairing.py::test_a_late_radar_is_paired_at_its_data_time_once_its_lateness_is_compensated"),
    ("the estimated time offset never compensated", "radar_lidar_calib/pipeline.py",
     "        if not c.estimate_time_offset or self.stats.used < 10:", "        if True:",
     "test/test_honesty.py::test_converged_only_when_right[late_turning]"),
    ("the exported model wraps F (LiDAR -> radar)", "radar_lidar_calib/gan/train.py",
     "if k.startswith(\"G.\")}", "if k.startswith(\"F.\")}",
     "test/test_gan.py::test_export_load_and_eager_agree_and_the_loader_refuses_what_it_must"),
    ("phase correlation's shift not snapped to its lattice", "radar_lidar_calib/register.py",
     "    du, dv = snap(du, SHIFT_QUANTUM), snap(dv, SHIFT_QUANTUM)", "    du, dv = float(du), float(dv)",
     "test/test_register.py::test_a_registration_is_the_same_bits_with_another_processors_last_bits"),
    ("the NCC's norm summed by a BLAS kernel", "radar_lidar_calib/register.py",
     "    den = np.sqrt(dot(a, a) * dot(b, b))", "    den = np.sqrt(np.dot(a, a) * dot(b, b))",
     "test/test_linalg.py::test_where_the_calibration_decides_no_blas_or_lapack_kernel_sums"),
    ("a running estimate published as accepted", "radar_lidar_calib/publication.py",
     "        if not summary[\"converged\"] or hold:\n            return None", "        if False:\n            return None",
     "test/test_publication.py::test_only_an_accepted_calibration_is_published_and_only_when_it_moved"),
    ("the accepted calibration replaced at every converged pair", "radar_lidar_calib/publication.py",
     "                           and not moved(new, old)):", "                           and False):",
     "test/test_publication.py::test_only_an_accepted_calibration_is_published_and_only_when_it_moved"),
    ("the rig's CAD pitch left out of the transform", "radar_lidar_calib/publication.py",
     "f.z, f.roll, f.pitch, self.yaw], float)", "f.z, f.roll, 0.0, self.yaw], float)",
     "test/test_publication.py::test_the_whole_transform_is_the_estimate_composed_with_the_rigs_fixed_parts"),
    ("diagnostics OK while calibrating", "radar_lidar_calib/health.py",
     "    return (WARN if stale or bad or converged is False else OK), reasons",
     "    return (WARN if stale or bad else OK), reasons",
     "test/test_health.py::test_the_level_rule"),
    ("the base_link -> radar joint without the LiDAR's mount", "radar_lidar_calib/exports.py",
     "xyzrpy_from_matrix(T_base_lidar @ cal.matrix())", "xyzrpy_from_matrix(cal.matrix())",
     "test/test_publication.py::test_the_pasted_forms_parse_back_to_the_whole_transform_with_the_time_offset"),
    ("the nodes' pair drawn at the stamp plus the lateness", "radar_lidar_calib/frontend.py",
     "        t_true = t_r - self.time_offset  # the radar data's true time",
     "        t_true = t_r + self.time_offset  # the radar data's true time",
     "test/test_pairing.py::test_the_node_front_end_moves_the_lidar_image_to_a_late_radars_data_time"),
    ("the nodes' pair drawn at the stamp plus the lateness, four processes", "radar_lidar_calib/frontend.py",
     "        t_true = t_r - self.time_offset  # the radar data's true time",
     "        t_true = t_r + self.time_offset  # the radar data's true time",
     "test/test_nodes.py::test_a_fusion_stack_receives_only_accepted_calibrations_whole_and_every_node_is_ok_once_converged"),
    ("a converged estimate accepted while a change builds", "radar_lidar_calib/publication.py",
     "        if not summary[\"converged\"] or hold:", "        if not summary[\"converged\"]:",
     "test/test_segments.py::test_no_accepted_calibration_is_published_while_a_change_builds"),
    ("the watch never alarms", "radar_lidar_calib/change.py",
     "        if self.statistic[k] <= c.threshold:", "        if True:",
     "test/test_segments.py::test_a_knock_closes_the_segment_at_its_change_point_and_the_estimate_follows_it"),
    ("the watch tests against an estimate not yet known", "radar_lidar_calib/pipeline.py",
     "                self.detector.ready = self._known()", "                self.detector.ready = True",
     "test/test_segments.py::test_a_pair_is_tested_only_while_the_estimate_is_known"),
    ("pairs standing still tested for a change", "radar_lidar_calib/change.py",
     "        if not testing or standing(row, c):", "        if not testing:",
     "test/test_change.py::test_pairs_standing_still_are_not_tested"),
    ("a change's pairs left in the old segment", "radar_lidar_calib/pipeline.py",
     "        before, after = [m for m in ms if m.stamp < start], [m for m in ms if m.stamp >= start]",
     "        before, after = ms, []",
     "test/test_segments.py::test_a_knock_closes_the_segment_at_its_change_point_and_the_estimate_follows_it"),
    ("a straight road's step: the translation not moved into the time offset", "radar_lidar_calib/segments.py",
     "        s_ = -float(d[:2] @ g) / float(g @ g)", "        s_ = float(d[:2] @ g) / float(g @ g)",
     "test/test_segments.py::test_a_step_on_a_straight_road_at_one_speed_is_reported_as_the_translation_or_the_time_offset"),
    ("the mount drift's share not clipped at its end", "radar_lidar_calib/datasets/simulator.py",
     "float(np.clip((t - t0) / max(t1 - t0, 1e-9), 0.0, 1.0))", "float(max((t - t0) / max(t1 - t0, 1e-9), 0.0))",
     "test/test_simulator.py::test_a_mount_drift_moves_the_radar_linearly_between_its_times_then_holds"),
    ("the drift test never alarms", "radar_lidar_calib/change.py",
     "        if self.drift[k] <= c.drift_threshold:", "        if True:",
     "test/test_segments.py::test_a_drift_of_a_degree_in_ten_minutes_is_reported_with_its_rate_and_followed"),
    ("the drift test's variance floored at one scatter, as the step test's", "radar_lidar_calib/change.py",
     "    v = np.maximum((e * e).sum(axis=0) / (len(t) - 2), DRIFT_FLOOR)",
     "    v = np.maximum((e * e).sum(axis=0) / (len(t) - 2), 1.0)",
     "test/test_change.py::test_a_drift_the_step_test_misses_is_found_with_its_rate"),
    ("the rejected-share CUSUM's share raised by its own run", "radar_lidar_calib/change.py",
     "        rejected, tested = self._before", "        rejected, tested = self.rejected, self.tested",
     "test/test_change.py::test_a_re_mount_soon_after_testing_starts_alarms_within_ten_pairs"),
    ("a change beyond the search without the full bootstrap", "radar_lidar_calib/pipeline.py",
     "        if cause in (\"rejected\", \"operator\") and self.rebootstrap_pairs:", "        if False:",
     "test/test_segments.py::test_a_re_mount_beyond_the_search_bootstraps_again"),
    ("a restored estimate not tested by the first pairs", "radar_lidar_calib/pipeline.py",
     "            self.detector.arm()", "            pass",
     "test/test_segments.py::test_a_restart_on_a_stale_state_file_detects_the_re_mount"),
    ("the closed segments not restored", "radar_lidar_calib/pipeline.py",
     "            self.segments.append(Segment.from_record(record, rows[k: k + n]))", "            pass",
     "test/test_segments.py::test_segments_and_changes_survive_the_state_file"),
    ("the node does not flag a change", "radar_lidar_calib/nodes/calibration_node.py",
     "        for _ in records:\n            self.publication.change()", "        for _ in records:\n            pass",
     "test/test_nodes.py::test_the_node_flags_a_knock_until_the_new_segment_converges_and_takes_the_operators_new_segment"),
    ("converged: released as soon as the strict rule fails (no hysteresis)", "radar_lidar_calib/statistics.py",
     "        elif not relaxed:\n            self.converged_since = None",
     "        elif not strict:\n            self.converged_since = None",
     "test/test_statistics.py::test_a_converged_estimate_stays_so_until_past_the_release_limits"),
    ("watching: a suspected change does not bring every pair back", "radar_lidar_calib/pipeline.py",
     "                    and not self.suspected())", "                    )",
     "test/test_pair_rate.py::test_the_first_pair_of_a_knock_brings_every_pair_back"),
    ("the watch judges the estimate known after the pair it tests", "radar_lidar_calib/pipeline.py",
     "                self.detector.ready = known", "                self.detector.ready = self._known()",
     "test/test_pair_rate.py::test_a_knock_is_tested_against_the_estimate_known_before_its_pairs_widen_it"),
    ("a calibration accepted while a restored one is tested", "radar_lidar_calib/pipeline.py",
     "                               or self.checking_restored > 0)", "                               )",
     "test/test_pair_rate.py::test_no_calibration_is_accepted_while_a_change_is_suspected_or_a_restored_one_tested"),
    ("lidar_bev_node's window misses a late radar scan's partners", "radar_lidar_calib/pair_rate.py",
     "    return start - margin <= stamp <= start + radar_period + margin",
     "    return start - margin <= stamp <= start + margin",
     "test/test_pair_rate.py::test_the_lidar_node_draws_every_cloud_the_kept_radar_scans_pair_with"),
    ("a young segment registered at the calibrating period", "radar_lidar_calib/pipeline.py",
     "        return bool(self.bootstrap is not None or self.stats.fitted < self.stats.config.min_pairs",
     "        return bool(self.bootstrap is not None",
     "test/test_pair_rate.py::test_a_segment_starts_at_every_pair_then_converges_at_the_calibrating_period"),
    ("a change building registered at the calibrating period", "radar_lidar_calib/pipeline.py",
     "                    or self.confirming is not None or self.change_building())",
     "                    or self.confirming is not None)",
     "test/test_pair_rate.py::test_the_first_pair_of_a_knock_brings_every_pair_back"),
    ("a BEV node draws its whole backlog in one callback", "radar_lidar_calib/nodes/bev_base.py",
     "        while self.pending and time.monotonic() <= deadline:", "        while self.pending:",
     "test/test_bad_input.py::test_a_backlog_of_scans_is_drawn_in_slices_that_hand_the_executor_back"),
    ("the BEV nodes never watch", "radar_lidar_calib/nodes/bev_base.py",
     "            self.pair_period = value", "            pass",
     "test/test_nodes.py::test_a_fusion_stack_receives_only_accepted_calibrations_whole_and_every_node_is_ok_once_converged"),
]


def copy_tree(dest: Path) -> None:
    """The working tree's files (tracked and new, not ignored) copied into ``dest``."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, check=True,
                           capture_output=True, text=True).stdout.split()
    for name in files:
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)


def run_tests(tree: Path, tests: list[str]) -> tuple[int, float]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    t0 = time.monotonic()
    rc = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests], cwd=tree,
                        env=env, capture_output=True).returncode
    return rc, time.monotonic() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", metavar="NAME", help="rows whose name contains one of these")
    args = ap.parse_args(argv)
    rows = [m for m in MUTATIONS if not args.only or any(o in m[0] for o in args.only)]
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base"
        copy_tree(base)
        for name, path, old, new, test in rows:
            text = (base / path).read_text()
            if text.count(old) != 1:
                raise SystemExit(f"{name}: the line to break is not once in {path}: {old!r}")
        rc, _ = run_tests(base, sorted({m[4] for m in rows}))
        if rc != 0:
            raise SystemExit(f"the unbroken tests fail (pytest exit {rc}): fix them first")
        print("| broken line | file | caught by | caught | s |\n|---|---|---|---|---|")
        missed = 0
        for name, path, old, new, test in rows:
            tree = Path(tmp) / "mutant"
            shutil.copytree(base, tree)
            target = tree / path
            target.write_text(target.read_text().replace(old, new))
            rc, seconds = run_tests(tree, [test])
            caught = rc == 1  # a failing test; 2-5 would be a broken run, not a caught break
            missed += not caught
            print(f"| {name} | `{path}` | `{test.split('::')[0]}::{test.split('::')[1]}` "
                  f"| {'yes' if caught else f'NO (exit {rc})'} | {seconds:.0f} |", flush=True)
            shutil.rmtree(tree)
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
