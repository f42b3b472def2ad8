"""`laundry experiment washer` end to end (graphs/washer.yaml: the simulated washer, the washer node, the
arm): run as the README writes it; a machine without cloth (the washer node says no_misplaced_cloth,
the executive waits); the arm's driver killed mid-pull (the cloth released where it is, the executive
reports it, the launcher restarts the driver, the experiment goes on; the recording keeps every outcome)."""

import json
import os
import signal
import uuid
from pathlib import Path

import pytest

from pipeline.session import wait_for
from tests.integration.test_robot_experiment_run import assert_no_survivor, start, survivors

WASHER = ["washer"]


@pytest.fixture(scope="module")
def sim_cache(tmp_path_factory):
    """One simulated-scene cache for the module: each cloth configuration is simulated once."""
    return tmp_path_factory.mktemp("sim_cache")


def run(args, cwd, timeout=900):
    marker = uuid.uuid4().hex
    proc, out = start(args, cwd, marker, experiment=WASHER)
    try:
        code = proc.wait(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert_no_survivor(marker, timeout=10)
    text = out.read_text()
    return code, text, json.loads(text.strip().splitlines()[-1])


def test_washer_experiment_as_the_readme_writes_it(tmp_path, sim_cache):
    """`laundry experiment washer --grasps 1` from a directory without the graph: the project's
    graphs/washer.yaml is found, the run directory lands under runs/."""
    work = tmp_path / "work"
    (work / "runs").mkdir(parents=True)
    (work / "runs" / "sim_cache").symlink_to(sim_cache)
    code, text, s = run(["--grasps", "1"], work)
    assert code == 0, text
    assert s["experiment"] == "washer" and s["grasps"] == 1 and not s["interrupted"], text
    assert s["washer_status"].get("ok", 0) >= 1 and s["executions"] >= 1, text
    assert "pulled" in text and "left the door" in text
    run_dirs = sorted((work / "runs").glob("experiment-washer-*"))
    assert len(run_dirs) == 1 and Path(s["run_dir"]) == run_dirs[0].resolve(), text
    assert (run_dirs[0] / "logs" / "washer.log").exists()


def test_washer_without_cloth_the_executive_waits(tmp_path, sim_cache):
    code, text, s = run(["--grasps", "1", "--set", "camera.has_cloth=false", "--stall", "25",
                         "--cache-dir", str(sim_cache), "--run-dir", str(tmp_path / "run")], tmp_path)
    assert code == 1, text                                  # no grasp made
    assert s["stalled"] and s["grasps"] == 0 and s["executions"] == 0, text
    assert set(s["washer_status"]) == {"no_misplaced_cloth"} and s["washer_status"]["no_misplaced_cloth"] >= 3, text


def _driver_pids(marker):
    pids = []
    for line in survivors(marker):
        pid = int(line.split(":")[0])
        try:
            env = Path(f"/proc/{pid}/environ").read_bytes()
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue
        if b'"node": "driver"' in env and b"pipeline.runtime" in Path(f"/proc/{pid}/cmdline").read_bytes():
            pids.append(pid)
    return pids


def test_driver_killed_mid_pull_the_cloth_is_released_and_the_experiment_goes_on(tmp_path, sim_cache):
    run_dir = tmp_path / "run"
    marker = uuid.uuid4().hex
    proc, out = start(["--grasps", "2", "--record", "--cache-dir", str(sim_cache), "--run-dir", str(run_dir)],
                      tmp_path, marker, experiment=WASHER)
    try:
        wait_for(lambda: proc.poll() is not None or "pull (" in out.read_text(), 600, interval=0.05,
                 what="the first pull")
        assert proc.poll() is None, out.read_text()
        pids = _driver_pids(marker)
        assert len(pids) == 1, survivors(marker)
        os.kill(pids[0], signal.SIGKILL)
        code = proc.wait(timeout=900)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert_no_survivor(marker, timeout=10)
    text = out.read_text()
    assert code == 0, text
    s = json.loads(text.strip().splitlines()[-1])
    assert s["grasps"] == 2 and s["driver_lost"] == 1, text
    assert "failed: driver lost in pull" in text and "released by driver_lost" in text, text
    assert "restarting 'driver'" in (run_dir / "launcher.log").read_text()

    # nothing recorded lost: every outcome and phase message the experiment saw is in the MCAP, and the
    # joint states of both drivers (before and after the restart)
    from rosbags.highlevel import AnyReader

    from pipeline.recording.fileinfo import read_info

    rec = run_dir / "washer.mcap"
    got: dict = {}
    with AnyReader([rec]) as r:
        for conn, _t, raw in r.messages():
            got.setdefault(conn.topic, []).append(r.deserialize(raw, conn.msgtype))
    outcomes = got["laundry/camera/grasp_outcome"]
    assert len(outcomes) == 2
    assert json.loads(outcomes[0].detail)["released_by"] == "driver_lost"
    assert any(m.code == "failed" and m.detail.startswith("driver lost") for m in got["laundry/executive/phase"])
    info = read_info(rec)
    for key in ("laundry/camera/grasp_outcome", "laundry/executive/phase"):
        assert info.channels[key].missed == 0, key


def test_a_configuration_out_of_reach_is_given_up_and_the_next_one_hung_in(tmp_path, sim_cache):
    """The machine stood 1.5 m away: no pose is in reach; after give_up_after poses out of reach in a row the
    executive says unreachable (instead of stalling on the configuration for ever) and the world hangs the
    next one in; with every configuration out of reach the run then ends stalled, no grasp made."""
    code, text, s = run(["--grasps", "1", "--stall", "90", "--set", "camera.sim_origin_m=[1.5, 1.5, -0.473]",
                         "--set", "executive.give_up_after=4", "--cache-dir", str(sim_cache),
                         "--run-dir", str(tmp_path / "run")], tmp_path)
    assert code == 1 and s["stalled"] and s["grasps"] == 0 and s["executions"] == 0, text
    assert s["given_up_unreachable"] >= 1 and s["skipped_out_of_reach"] >= 4, text
    import re

    assert re.search(r"unreachable: [45] poses in a row out of reach", text), text   # checked 5 to a frame
    assert "hanging the next one in" in (tmp_path / "run" / "logs" / "camera.log").read_text()
