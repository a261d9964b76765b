"""Path checks kept on disk (coopctrl.pathstore): reused by the next command of one
motion, never for another motion, another model or another code; whole files only."""

from __future__ import annotations

import json

import pytest

from coopctrl import pathstore
from coopctrl.build import BuildCache, build_run, motion_digest, system_from_scenario
from coopctrl.pathstore import PathStore
from coopctrl.scenario import load_scenario

#: The 1 s runs end before fig2's disturbances act, which build_run says.
pytestmark = pytest.mark.filterwarnings("ignore:disturbance")


def _report(scenario, store):
    cache = BuildCache(store=store)
    system = cache.system(scenario)
    return build_run(scenario, "inverse-dynamics", system=system, cache=cache).path_report


def test_a_second_command_reuses_the_check_and_gets_the_same_report(tmp_path, monkeypatch):
    scenario = load_scenario("fig2", ["duration=1.0"])
    store = PathStore(tmp_path)
    first = _report(scenario, store)
    assert len(list((tmp_path / "paths").glob("*.json"))) == 1

    def no_check(*args, **kwargs):
        raise AssertionError("the path check ran although it was stored")

    monkeypatch.setattr("coopctrl.build.check_path", no_check)
    assert _report(scenario, store) == first  # a new cache: read from the file
    with pytest.raises(AssertionError, match="path check ran"):
        _report(load_scenario("fig2", ["duration=1.1"]), store)  # another motion


def test_the_key_follows_the_motion_the_models_and_the_code(monkeypatch, tmp_path):
    scenario = load_scenario("fig2")
    system = system_from_scenario(scenario)
    store = PathStore(tmp_path)
    key = store.key(motion_digest(scenario), system)
    moved = load_scenario("fig2", ["reference.x=[[0.06, 0.2]]"])
    assert store.key(motion_digest(moved), system) != key
    longer = system.copy()
    longer.follower.model.lowerPositionLimit[0] -= 0.1  # what a changed URDF would give
    assert store.key(motion_digest(scenario), longer) != key
    for change in ("path_check.spacing=0.02", "sensor.stiffness=[3000, 3000, 300]"):
        assert store.key(motion_digest(load_scenario("fig2", [change])), system) != key
    guess = load_scenario("fig2", ["system.leader_guess=[-0.4, 1.0, -0.5]"])
    assert store.key(motion_digest(guess), system) != key
    assert store.key(motion_digest(load_scenario("fig2", ["object.mass=35"])), system) == key
    monkeypatch.setattr(pathstore, "_code_stamp", lambda: "an edited checkout")
    assert store.key(motion_digest(scenario), system) != key


def test_an_unreadable_file_is_a_miss_and_a_failed_check_is_not_kept(tmp_path):
    scenario = load_scenario("fig2", ["duration=1.0"])
    store = PathStore(tmp_path)
    key = store.key(motion_digest(scenario), system_from_scenario(scenario))
    (tmp_path / "paths").mkdir()
    (tmp_path / "paths" / f"{key}.json").write_text('{"samples": 3')  # cut short
    assert store.load(key) is None
    (tmp_path / "paths" / f"{key}.json").write_text(
        json.dumps(
            {
                "samples": "many",
                "spacing_s": 0.01,
                "min_manipulability": {},
                "min_manipulability_time_s": {},
                "min_joint_margin_rad": {},
            }
        )
    )
    assert store.load(key) is None  # parsed, but not what a check writes
    report = _report(scenario, store)
    assert PathStore(tmp_path).load(key) == report
    assert json.loads((tmp_path / "paths" / f"{key}.json").read_text())["samples"] == 101
    assert not list((tmp_path / "paths").glob(".*"))  # no temporary file left
    bad = load_scenario("fig2", ["duration=1.0", "path_check.min_manipulability=10"])
    with pytest.raises(Exception, match="manipulability"):
        _report(bad, store)
    assert len(list((tmp_path / "paths").glob("*.json"))) == 1


def test_the_environment_chooses_the_folder_or_none(monkeypatch, tmp_path):
    monkeypatch.setenv("COOPCTRL_CACHE", str(tmp_path / "here"))
    assert PathStore.default() == PathStore(tmp_path / "here")
    monkeypatch.setenv("COOPCTRL_CACHE", "off")
    assert PathStore.default() is None
    monkeypatch.delenv("COOPCTRL_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert PathStore.default() == PathStore(tmp_path / "xdg" / "coopctrl")


def test_a_folder_given_as_text_works_and_files_are_readable_by_others(tmp_path):
    scenario = load_scenario("fig2", ["duration=1.0"])
    store = PathStore(str(tmp_path / "as-text"))
    report = _report(scenario, store)
    (path,) = (tmp_path / "as-text" / "paths").glob("*.json")
    assert path.stat().st_mode & 0o777 == 0o644
    assert store.load(path.stem) == report
    data = json.loads(path.read_text())
    data["min_manipulability"]["leader"] = float("nan")
    path.write_text(json.dumps(data))  # Python writes NaN; a check never does
    assert store.load(path.stem) is None
