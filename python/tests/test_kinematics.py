"""The batched kinematics against the command line on the same inputs, and the refusals."""

import json

import numpy as np
import pytest

import fulcrum


def random_master_q(rng, n):
    lim = fulcrum.Robot().master_limits()
    return rng.uniform(lim[:, 0] * 0.9, lim[:, 1] * 0.9, size=(n, 6))


def random_slave_joints(rng, n):
    lim = fulcrum.Robot().slave_limits()
    return rng.uniform(lim[:, 0], lim[:, 1], size=(n, 6))


def test_master_fk_equals_the_cli(cli):
    q = random_master_q(np.random.default_rng(1), 200)
    g, ok = fulcrum.master_fk(q)
    assert g.shape == (200, 4, 4) and ok.all()
    lines = "".join(json.dumps({"q": list(r)}) + "\n" for r in q)
    answers = cli("kin", "master-fk", stdin=lines)
    np.testing.assert_allclose(g, np.array([a["g"] for a in answers]), rtol=0, atol=1e-14)
    np.testing.assert_allclose(fulcrum.master_fk(q[3]), g[3], rtol=0, atol=0)


def test_slave_fk_and_ik_equal_the_cli_and_agree_on_what_is_reachable(cli):
    j = random_slave_joints(np.random.default_rng(2), 300)
    g, ok = fulcrum.slave_fk(j)
    lines = "".join(json.dumps({"joints": dict(zip(fulcrum.SLAVE_JOINTS, r))}) + "\n" for r in j)
    answers = cli("kin", "slave-fk", "--cold", stdin=lines)
    assert [("error" not in a) for a in answers] == list(ok)
    assert 0 < ok.sum() < len(ok), "the sample should hold reachable and unreachable joints"
    np.testing.assert_allclose(g[ok], np.array([a["g_ft"] for a in answers if "error" not in a]), atol=1e-12)
    assert np.isnan(g[~ok]).all()

    joints, branch, ik_ok = fulcrum.slave_ik(g[ok])
    assert ik_ok.all(), "IK answers every pose FK answered"
    lines = "".join(json.dumps({"g_ft": m.tolist()}) + "\n" for m in g[ok])
    answers = cli("kin", "slave-ik", "--independent", stdin=lines)
    np.testing.assert_allclose(
        joints, np.array([[a["joints"][k] for k in fulcrum.SLAVE_JOINTS] for a in answers]), atol=1e-12
    )
    assert branch == [a["branch"] for a in answers]
    back, ok2 = fulcrum.slave_fk(joints)
    assert ok2.all()
    np.testing.assert_allclose(back, g[ok], atol=1e-9)


def test_trajectory_ik_chooses_each_solution_next_to_the_previous_one(cli):
    j = np.array(fulcrum.slave_ik(fulcrum.Robot().home_pose())[0])
    path = np.array([j + [0, 0, 0, 0, 0.02 * k, 0.01 * k] for k in range(20)])
    g, ok = fulcrum.slave_fk(path)
    assert ok.all()
    joints, _, ok = fulcrum.slave_ik(g, trajectory=True)
    lines = "".join(json.dumps({"g_ft": m.tolist()}) + "\n" for m in g)
    answers = cli("kin", "slave-ik", stdin=lines)
    np.testing.assert_allclose(joints, [[a["joints"][k] for k in fulcrum.SLAVE_JOINTS] for a in answers], atol=1e-12)


def test_jacobians_match_finite_differences_of_fk():
    rng = np.random.default_rng(3)
    q = random_master_q(rng, 1)[0]
    js = fulcrum.master_jacobian(q)
    h = 1e-6
    g0 = fulcrum.master_fk(q)
    for k in range(6):
        dq = np.zeros(6)
        dq[k] = h
        dg = (fulcrum.master_fk(q + dq) - fulcrum.master_fk(q - dq)) / (2 * h)
        # The spatial twist: dg g^-1 = [w^ v; 0 0].
        t = dg @ np.linalg.inv(g0)
        v, w = t[:3, 3], np.array([t[2, 1], t[0, 2], t[1, 0]])
        np.testing.assert_allclose(js[:, k], np.concatenate([v, w]), atol=1e-6)
    j = np.array(fulcrum.slave_ik(fulcrum.Robot().home_pose())[0]) + [0.01, -0.01, 0.005, 0.1, 0.2, 0.1]
    jb = fulcrum.slave_jacobian(j, frame="body")
    g0 = fulcrum.slave_fk(j)
    for k in range(6):
        dj = np.zeros(6)
        dj[k] = h
        dg = (fulcrum.slave_fk(j + dj) - fulcrum.slave_fk(j - dj)) / (2 * h)
        t = np.linalg.inv(g0) @ dg
        v, w = t[:3, 3], np.array([t[2, 1], t[0, 2], t[1, 0]])
        np.testing.assert_allclose(jb[:, k], np.concatenate([v, w]), atol=1e-5)


def test_refusals_name_the_value():
    lim = fulcrum.Robot().master_limits()
    q = np.zeros(6)
    q[1] = lim[1, 1] + 0.1
    with pytest.raises(fulcrum.FulcrumError, match="master_fk"):
        fulcrum.master_fk(q)
    g, ok = fulcrum.master_fk(np.stack([np.zeros(6), q]))
    assert list(ok) == [True, False] and np.isnan(g[1]).all()

    far = fulcrum.Robot().home_pose()
    far[2, 3] = 2.0
    with pytest.raises(fulcrum.FulcrumError, match="insertion"):
        fulcrum.slave_ik(far)
    j = np.array(fulcrum.slave_ik(fulcrum.Robot().home_pose())[0])
    j[0] = 5.0
    with pytest.raises(fulcrum.FulcrumError, match="l0"):
        fulcrum.slave_fk(j)


def test_bad_shapes_and_values_raise_value_error_naming_them():
    with pytest.raises(ValueError, match=r"q: shape \(5,\)"):
        fulcrum.master_fk(np.zeros(5))
    with pytest.raises(ValueError, match=r"q\[2\] = nan is not finite"):
        fulcrum.master_fk([0, 0, np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match=r"q\[1, 4\] = inf"):
        fulcrum.master_fk(np.array([np.zeros(6), [0, 0, 0, 0, np.inf, 0]]))
    with pytest.raises(ValueError, match="g_ft: shape"):
        fulcrum.slave_ik(np.eye(3))
    with pytest.raises(ValueError, match="not an array of numbers"):
        fulcrum.slave_fk(["a"] * 6)
    with pytest.raises(fulcrum.FulcrumError, match="rigid"):
        fulcrum.slave_ik(np.eye(4) * 2)
    with pytest.raises(ValueError, match="frame"):
        fulcrum.master_jacobian(np.zeros(6), frame="world")


def test_a_robot_file_loads_and_a_bad_one_is_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot]\nname = 3\n")
    with pytest.raises(fulcrum.FulcrumError):
        fulcrum.Robot(str(bad))
    assert fulcrum.Robot().name
    assert json.loads(fulcrum.Robot().describe_json())["robot"]["name"] == fulcrum.Robot().name
