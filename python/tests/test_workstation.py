"""The workstation from Python: the run against `fulcrum sim --json`, the CRTK reads and commands,
the console's buttons, repeatability, the log reader."""

import numpy as np
import pytest

import fulcrum


def without_wall_clock(summary):
    s = dict(summary)
    s.pop("realtime_factor")
    return s


@pytest.mark.parametrize("safety", [True, False])
def test_run_equals_fulcrum_sim(cli, tmp_path, safety):
    args = ["sim", "--duration", "1", "--seed", "3", "--no-log", "--json", "--out", str(tmp_path)]
    if not safety:
        args.append("--no-safety")
    (expected,) = cli(*args)
    got = fulcrum.run(duration=1.0, seed=3, safety=safety)
    assert without_wall_clock(got) == without_wall_clock(expected)
    assert got["cycles"] > 1000 and got["joints"]["l0"]["rms_error"] > 0


def test_the_console_buttons_cross_the_link_and_servo_jp_is_refused_until_homed():
    ws = fulcrum.Workstation(seed=5)
    assert ws.operating_state() == "DISABLED" and not ws.is_homed()
    with pytest.raises(fulcrum.FulcrumError, match="DISABLED"):
        ws.servo_jp(ws.setpoint_js())
    assert ws.enable(wait=0.5)
    assert ws.home(wait=5.0)
    assert ws.operating_state() == "ENABLED"
    events = [e["event"] for e in ws.events()]
    assert "homing_started" in events and "homed" in events

    # A jump of the setpoint is a spike to the safety monitor: clamped, and the event says so.
    q = ws.setpoint_js()
    q[3] += 0.05
    ws.servo_jp(q)
    ws.step()
    assert ws.safety_response() == "clamp"
    assert [(e["check"], e["what"]) for e in ws.safety_events()] == [("setpoint_spike", "theta0")]
    # A ramp is followed.
    q = ws.setpoint_js()
    for _ in range(50):
        q[3] += 0.001
        ws.servo_jp(q)
        ws.step()
    np.testing.assert_allclose(ws.setpoint_cp(), fulcrum.slave_fk(q[:6]), atol=1e-9)
    ws.step(n=500)
    assert abs(ws.measured_js()[3] - q[3]) < 2e-3
    np.testing.assert_allclose(ws.measured_cp(), fulcrum.slave_fk(ws.measured_js()[:6]), atol=1e-6)

    lim = fulcrum.Robot().slave_limits()
    q[0] = lim[0, 1] + 0.01
    with pytest.raises(fulcrum.FulcrumError, match="l0"):
        ws.servo_jp(q)
    with pytest.raises(ValueError, match="shape"):
        ws.servo_jp(np.zeros(5))
    with pytest.raises(ValueError, match="grip"):
        ws.step(grip=2.0)
    with pytest.raises(ValueError, match="hand_pose or master_q"):
        ws.step(hand_pose=np.eye(4), master_q=np.zeros(6))


def test_servo_cp_and_servo_cv_move_the_tool():
    ws = fulcrum.Workstation(seed=2)
    assert ws.enable(wait=0.5) and ws.home(wait=5.0)
    tip0 = ws.measured_tip()
    done, refusal = ws.servo_cv([0.0, 0.01, 0.0], n=1000)
    assert (done, refusal) == (1000, None)
    ws.step(n=200)
    moved = ws.measured_tip() - tip0
    np.testing.assert_allclose(moved, [0.0, 0.01, 0.0], atol=5e-4)
    g = ws.setpoint_cp()
    g[2, 3] += 0.01
    ws.servo_cp(g)
    np.testing.assert_allclose(ws.setpoint_cp(), g, atol=1e-9)
    g[2, 3] = 1.0
    with pytest.raises(fulcrum.FulcrumError, match="insertion"):
        ws.servo_cp(g)


def test_the_same_seed_gives_the_same_run_and_reset_starts_again():
    a, b = fulcrum.Workstation(seed=9), fulcrum.Workstation(seed=9)
    for ws in (a, b):
        ws.enable(wait=0.5)
        ws.home(wait=5.0)
        ws.step(master_q=[0.05, 0.02, 0.01, 0.1, 0.0, 0.0], engage=True, n=300)
    assert a.teleop_engaged()
    np.testing.assert_array_equal(a.measured_js(), b.measured_js())
    a.reset()
    assert a.operating_state() == "DISABLED" and a.cycle == 0 and a.events() == []


def engaged_with_the_hand_10_mm_ahead(ws):
    """Enables, homes and engages `ws`; the handle's home moved 10 mm along x."""
    ws.enable(wait=0.5)
    ws.home(wait=5.0)
    ws.step(engage=True, n=200)
    assert ws.teleop_engaged()
    g = ws.handle_home()
    g[0, 3] += 0.01
    return g


def test_engaging_maps_the_hand_onto_the_slave():
    ws = fulcrum.Workstation(seed=4)
    g = engaged_with_the_hand_10_mm_ahead(ws)
    before = ws.measured_tip()
    ws.step(hand_pose=g, engage=True, n=1500)
    assert np.linalg.norm(ws.measured_tip() - before) > 1e-3


def test_the_mark_button_sends_the_supervisory_mode_s_goal(tmp_path):
    # The built-in robot in the supervisory mode with marked goals.
    from pathlib import Path

    built = (Path(__file__).resolve().parents[2] / "robots" / "berkeley-ucsf-1999.toml").read_text()
    assert 'architecture = "none"' in built and 'supervisory_goals = "periodic"' in built
    robot = tmp_path / "marked.toml"
    robot.write_text(
        built.replace('architecture = "none"', 'architecture = "supervisory"', 1).replace(
            'supervisory_goals = "periodic"', 'supervisory_goals = "marked"', 1
        )
    )
    ws = fulcrum.Workstation(robot=robot, seed=4)
    g = engaged_with_the_hand_10_mm_ahead(ws)
    before = ws.measured_tip()
    # The hand moves 10 mm: without a mark the slave holds.
    ws.step(hand_pose=g, engage=True, n=1500)
    assert np.linalg.norm(ws.measured_tip() - before) < 2e-4
    # A mark: the slave goes to the hand's pose.
    ws.step(hand_pose=g, engage=True, n=1500, mark_goal=True)
    assert np.linalg.norm(ws.measured_tip() - before) > 2e-3


def test_read_log_gives_each_topic_as_arrays(tmp_path):
    log = tmp_path / "run.mcap"
    summary = fulcrum.run(duration=0.5, seed=2, log=log)
    topics = fulcrum.read_log(log)
    js = topics["/slave/measured_js"]
    assert js["position"].shape == (summary["cycles"], 7)
    assert js["name"][0] == fulcrum.SERVO_JOINTS
    assert np.all(np.diff(js["log_time"]) > 0)
    sp = topics["/slave/setpoint_js"]["position"]
    rms_l0_mm = 1e3 * np.sqrt(np.mean((sp[:, 0] - js["position"][:, 0]) ** 2))
    assert rms_l0_mm > 0
    state = topics["/slave/operating_state"]
    assert state["state"][-1] == "ENABLED" and state["is_homed"].dtype == bool
    pose = topics["/slave/measured_cp"]
    q = np.stack([pose[f"pose.orientation.{c}"] for c in "xyzw"], axis=1)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    with pytest.raises(fulcrum.FulcrumError, match="nothing.mcap"):
        fulcrum.read_log(tmp_path / "nothing.mcap")


def test_a_log_decodes_in_the_mcap_projects_own_protobuf_reader_as_read_log_reads_it(tmp_path):
    # The schemas a log carries are enough for a reader that knows nothing of fulcrum: the
    # `mcap` package with its protobuf decoder, which builds the messages from each channel's
    # file descriptor set, as Foxglove does.
    # scripts/test-python installs both: a missing one fails the test rather than skipping it.
    import mcap.reader as reader_mod
    import mcap_protobuf.decoder as decoder
    log = tmp_path / "run.mcap"
    fulcrum.run(scenario="palpation", architecture="pf", duration=3.0, seed=4, log=log)
    ours = fulcrum.read_log(log)
    theirs = {}
    with open(log, "rb") as f:
        reader = reader_mod.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert (schema.encoding, channel.message_encoding) == ("protobuf", "protobuf")
            theirs.setdefault(channel.topic, []).append((schema.name, decoded))
    assert set(theirs) == set(ours)
    names = {topic: {name for name, _ in msgs} for topic, msgs in theirs.items()}
    assert names["/slave/measured_js"] == {"fulcrum.JointState"}
    assert names["/slave/measured_cp"] == {"foxglove.PoseInFrame"}
    assert names["/scene"] == {"foxglove.SceneUpdate"} and names["/tf"] == {"foxglove.FrameTransforms"}
    assert names["/slave/measured_cf"] == {"fulcrum.WrenchStamped"}
    js = np.array([list(m.position) for _, m in theirs["/slave/measured_js"]])
    np.testing.assert_array_equal(js, ours["/slave/measured_js"]["position"])
    assert list(theirs["/slave/measured_js"][0][1].name) == fulcrum.SERVO_JOINTS
    force = np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z] for _, m in theirs["/slave/measured_cf"]])
    for k, c in enumerate("xyz"):
        np.testing.assert_array_equal(force[:, k], ours["/slave/measured_cf"][f"wrench.force.{c}"])
    assert np.linalg.norm(force, axis=1).max() > 0.1
    stamps = [m.header.stamp.ToNanoseconds() for _, m in theirs["/slave/measured_js"]]
    np.testing.assert_array_equal(np.array(stamps) * 1e-9, ours["/slave/measured_js"]["log_time"])
    scene = theirs["/scene"][0][1]
    assert scene.entities[0].frame_id == "fulcrum" and len(scene.entities[0].lines) == 3
    states = {m.State.Name(m.state) for _, m in theirs["/slave/operating_state"]}
    assert "ENABLED" in states


def test_a_log_cut_short_is_read_to_its_last_complete_chunk_with_a_warning(tmp_path):
    # A run killed mid-write leaves a log without its summary: cut a finished one in half.
    log = tmp_path / "run.mcap"
    summary = fulcrum.run(duration=5.0, seed=2, log=log)
    data = log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.warns(UserWarning, match="last complete chunk"):
        topics = fulcrum.read_log(cut)
    n = len(topics["/slave/measured_js"]["log_time"])
    assert 0 < n < summary["cycles"]
    whole = fulcrum.read_log(log)["/slave/measured_js"]["position"]
    np.testing.assert_array_equal(topics["/slave/measured_js"]["position"], whole[:n])


def test_read_log_as_data_frames(tmp_path):
    pd = pytest.importorskip("pandas")
    log = tmp_path / "run.mcap"
    fulcrum.run(duration=0.2, log=log)
    frames = fulcrum.read_log(log, frame=True)
    df = frames["/slave/measured_js"]
    assert isinstance(df, pd.DataFrame) and "position[6]" in df.columns


def test_force_feedback_run_matches_the_cli_and_its_log_gives_the_port_energy(cli, tmp_path):
    (expected,) = cli("sim", "--scenario", "palpation", "--architecture", "pf", "--no-log", "--json", "--out", str(tmp_path))
    log = tmp_path / "ff.mcap"
    got = fulcrum.run(scenario="palpation", architecture="pf", log=log)
    assert without_wall_clock(got) == without_wall_clock(expected)
    assert got["architecture"] == "pf" and got["max_hand_force_n"] > 0.3
    # The power at the two ports from the logged twists and wrenches (docs/teleoperation.md):
    # the hand's weighted by motion scale over force scale (rotation mapped one to one).
    t = fulcrum.read_log(log)

    def stack(topic, field, parts):
        return np.stack([t[topic][f"{field}.{p}.{c}"] for p in parts for c in "xyz"], axis=1)

    v_m = stack("/master/measured_cv", "twist", ("linear", "angular"))
    f_m = stack("/master/servo_cf", "wrench", ("force", "torque"))
    v_s = stack("/slave/measured_cv", "twist", ("linear", "angular"))
    f_s = stack("/slave/measured_cf", "wrench", ("force", "torque"))
    a, b = got["motion_scale"], got["force_scale"]
    hand = -(a * np.sum(f_m[:, :3] * v_m[:, :3], axis=1) + np.sum(f_m[:, 3:] * v_m[:, 3:], axis=1)) / b
    tissue = np.sum(f_s * v_s, axis=1)
    energy = np.cumsum((hand + tissue) * 1e-3)
    assert min(0.0, energy.min()) == pytest.approx(got["min_port_energy_j"], abs=1e-9)
    assert energy[-1] == pytest.approx(got["port_energy_j"], abs=1e-9)
    with pytest.raises(ValueError, match="telepathy"):
        fulcrum.run(duration=0.1, architecture="telepathy")


def test_the_supervisory_mode_logs_its_prediction_beside_the_confirmed_pose(tmp_path):
    log = tmp_path / "supervisory.mcap"
    got = fulcrum.run(scenario="palpation", architecture="supervisory", log=log)
    assert got["architecture"] == "supervisory" and got["max_hand_force_n"] == 0.0
    sv = got["supervisory"]
    assert sv["goals_sent"] > 50 and sv["prediction_max_mm"] < 1e-6
    # The lead of the prediction over the confirmed pose, from the log, is the summary's.
    t = fulcrum.read_log(log)

    def position(topic):
        return np.stack([t[topic][f"pose.position.{c}"] for c in "xyz"], axis=1)

    lead = np.linalg.norm(position("/master/predicted_cp") - position("/master/confirmed_cp"), axis=1)
    assert np.sqrt(np.mean(lead**2)) * 1e3 == pytest.approx(sv["lead_rms_mm"], rel=1e-9)
    assert lead.max() * 1e3 == pytest.approx(sv["lead_max_mm"], rel=1e-9)


def test_a_setup_runs_as_fulcrum_sim_setup_runs_it(cli, tmp_path):
    args = ["sim", "--setup", "bimanual", "--scenario", "bimanual-knot-tying", "--duration", "1", "--seed", "4"]
    (expected,) = cli(*args, "--no-log", "--json", "--out", str(tmp_path / "cli"))
    log = tmp_path / "setup.mcap"
    got = fulcrum.run_setup("bimanual", "bimanual-knot-tying", duration=1.0, seed=4, log=log)
    for summary in (got, expected):
        summary.pop("realtime_factor", None)
        for arm in summary["arms"].values():
            arm.pop("realtime_factor", None)
    assert got == expected
    assert set(got["arms"]) == {"arm1", "arm2"} and got["min_instrument_distance_mm"] > 5
    topics = fulcrum.read_log(log)
    assert "/arm1/slave/measured_js" in topics and "/arm2/slave/measured_js" in topics
    with pytest.raises(ValueError, match="setup `nowhere`"):
        fulcrum.run_setup("nowhere")
    with pytest.raises(ValueError, match="--scenario"):
        fulcrum.run_setup(scenario="no-such-scenario")
