"""Gymnasium's originals built without notices about their files (`envs.originals.make_gymnasium`),
and MuJoCo's other warnings still shown."""

import mujoco

from envs import originals

# HalfCheetah's file sets its total mass this way; MuJoCo 4 warns that the attribute is deprecated.
_TOTAL_MASS_XML = (
    '<mujoco><compiler settotalmass="3"/><worldbody>'
    '<body><joint type="free"/><geom size="0.1"/></body></worldbody></mujoco>'
)


def test_halfcheetah_is_built_silently_and_leaves_no_log_file(tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    env = originals.make_gymnasium("halfcheetah")
    assert abs(env.unwrapped.model.body_mass.sum() - 14.0) < 1e-9  # the attribute still applied
    out, err = capfd.readouterr()
    assert "settotalmass" not in out + err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert mujoco.get_mju_user_warning() is None  # MuJoCo's own handling is back


def test_other_warnings_are_printed_and_logged_as_mujoco_does(tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    with originals._mujoco_warnings_without("a phrase no warning has"):
        mujoco.MjModel.from_xml_string(_TOTAL_MASS_XML)
    out, _ = capfd.readouterr()
    assert "WARNING: compiler attribute 'settotalmass' is deprecated" in out
    assert "settotalmass" in (tmp_path / "MUJOCO_LOG.TXT").read_text()


def test_a_handler_set_before_gets_the_other_warnings(monkeypatch):
    seen = []
    mujoco.set_mju_user_warning(seen.append)
    try:
        with originals._mujoco_warnings_without("a phrase no warning has"):
            mujoco.MjModel.from_xml_string(_TOTAL_MASS_XML)
        assert len(seen) == 1 and "settotalmass" in seen[0]
        assert mujoco.get_mju_user_warning() is not None
    finally:
        mujoco.set_mju_user_warning(None)
