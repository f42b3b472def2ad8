"""The replay line `laundry demo` prints works as printed, on a short demo of the default graph (real
processes, real Zenoh, the simulated world); and when a recording cannot stand in for a node, the
error says which node, which keys it lacks and what to pass instead."""

import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAUNDRY = shutil.which("laundry") or str(Path(sys.executable).parent / "laundry")


def env():
    return dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p))


def run(argv, cwd, timeout=900):
    argv = list(argv)
    if argv[0] == "laundry" and not Path(LAUNDRY).exists():
        argv = [sys.executable, "-m", "pipeline"] + argv[1:]
    elif argv[0] == "laundry":
        argv[0] = LAUNDRY
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env())


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """A 90 s `laundry demo` in a fresh folder (the simulated scene settled beforehand into the
    graph's cache, runs/sim_cache, as a first demo run leaves it)."""
    cwd = tmp_path_factory.mktemp("demo")
    shutil.copy(ROOT / "pipeline.yaml", cwd / "pipeline.yaml")
    warm = subprocess.run([sys.executable, "-c", "from sim.world import build_world; "
                           "build_world(['hand_towel'], 1, 'picoflexx', [12, 20], 'runs/sim_cache')"],
                          cwd=cwd, env=env(), capture_output=True, text=True, timeout=600)
    assert warm.returncode == 0, warm.stderr
    out = run(["laundry", "demo", "--duration", "90"], cwd)   # the world settles slowly on a loaded machine
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    line = next(l for l in out.stdout.splitlines() if l.strip().startswith("replay it"))
    cmd = line.split("replay it", 1)[1].split("   (", 1)[0].strip()
    return cwd, cmd


def test_demo_replay_line_works_as_printed(demo):
    cwd, cmd = demo
    assert cmd.startswith("laundry replay recordings/laundry-") and cmd.endswith("--graph pipeline.yaml --rate 0 --compare")
    rec = cwd / shlex.split(cmd)[2]
    from pipeline.recording.fileinfo import read_info

    info = read_info(rec)
    answered = info.channels["laundry/wrinkles/grasps"].count
    assert answered >= 1
    out = run(shlex.split(cmd), cwd)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-4000:]
    assert "the recording stands in for camera; live nodes: wrinkles, executive, controller, driver" in out.stdout
    assert "every one handled" in out.stdout
    rows = {l.split()[0]: l.split() for l in out.stdout.splitlines() if l.startswith("laundry/")}
    for key in ("laundry/wrinkles/grasps", "laundry/wrinkles/cloud", "laundry/wrinkles/entropy"):
        recorded, new, equal, missing, status = rows[key][1], rows[key][2], rows[key][3], rows[key][6], rows[key][8]
        assert status == "equal" and equal == recorded == str(answered) and missing == "0", rows[key]
        assert int(new) == info.channels["laundry/camera/depth"].count          # rate 0: every frame answered
    assert rows["laundry/controller/command"][-4:] == ["differs", "(timed,", "not", "counted)"] or \
        rows["laundry/controller/command"][8] == "equal"
    assert "all outputs equal the recording" in out.stdout


def test_a_recording_lacking_a_published_output_names_node_keys_and_what_to_pass(demo):
    cwd, cmd = demo
    rec = shlex.split(cmd)[2]
    out = run(["laundry", "replay", rec, "--graph", "pipeline.yaml", "--exclude", "camera_info"], cwd)
    assert out.returncode == 2
    assert "the recording cannot stand in for node 'camera' of pipeline.yaml: it lacks laundry/camera/camera_info" \
        in out.stderr, out.stderr
    assert "pass --replace camera to let it stand in anyway" in out.stderr
