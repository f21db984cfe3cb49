"""The diagnostics' rule, without rclpy: OK only when converged with fresh inputs and no recent bad
input; WARN while calibrating, stale or fed bad input; ERROR for a change not yet re-converged or
no ego-motion at all. Only the topics taken now, against their own rate, can be stale."""
from radar_lidar_calib.health import ego_motion_missing, ERROR, Inputs, level, OK, WARN


def test_the_level_rule():
    assert level(True) == (OK, [])
    assert level(None) == (OK, [])  # a node that does not calibrate, working
    assert level(False) == (WARN, [])  # calibrating
    lvl, why = level(True, stale=["/lidar/bev"])
    assert lvl == WARN and why == ["no message for over 2 s on /lidar/bev"]
    assert level(True, bad="bad input dropped in the last 10 s: /radar/polar: encoding = rgb8")[0] == WARN
    lvl, why = level(True, change_pending=True)
    assert lvl == ERROR and "the mounting changed" in why[0]
    assert level(False, change_pending=True)[0] == ERROR
    lvl, why = level(False, stale=["/imu/data"], no_ego_motion="no ego-motion: none of 9 pairs had a trajectory")
    assert lvl == ERROR and why[0].startswith("no ego-motion") and "/imu/data" in why[1]


def test_only_a_topic_taken_now_that_has_delivered_can_be_stale_against_its_own_rate():
    inputs = Inputs()
    inputs.take("/radar/bev_raw", 0.25)
    inputs.take("/lidar/bev", 0.1)
    inputs.take("/imu/data", 0.01)  # a rig without an IMU: nothing ever comes
    inputs.take("/slow", 1.0)  # a topic expected once a second: stale after 3 s, not 2
    for t in ("/radar/bev_raw", "/lidar/bev", "/slow"):
        inputs.count(t)
        inputs.arrive(t, now=100.0)
    assert inputs.stale(now=101.9) == []
    assert inputs.stale(now=102.1) == ["/radar/bev_raw", "/lidar/bev"]
    inputs.drop("/radar/bev_raw")  # the mounting is known: the raw BEVs are not taken any more
    assert inputs.stale(now=102.9) == ["/lidar/bev"] and inputs.stale(now=103.1) == ["/lidar/bev", "/slow"]
    inputs.arrive("/lidar/bev", now=103.0)
    assert inputs.stale(now=104.0) == ["/slow"]
    values = inputs.values(now=104.0)
    assert values["age_s /lidar/bev"] == 1.0 and values["received /slow"] == 1 and "age_s /imu/data" not in values


def test_no_ego_motion_is_told_from_the_pairs_deskew_modes():
    assert ego_motion_missing({}) == ""  # too few pairs to tell
    assert ego_motion_missing({"none": 4}) == ""
    assert "none of 5 pairs" in ego_motion_missing({"none": 5, "imu": 0})
    assert ego_motion_missing({"none": 30, "odometry": 1}) == ""
