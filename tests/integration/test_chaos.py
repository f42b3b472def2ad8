"""`laundry chaos`: random SIGKILLs and cuts under load, then every loss accounted for."""

import json
import subprocess
import sys


def test_chaos_run_accounts_for_every_message(tmp_path):
    sink = tmp_path / "sink.jsonl"
    g = tmp_path / "g.yaml"
    g.write_text(f"""\
name: chaos-test
nodes:
  - id: src
    operator: pipeline.examples:Counter
    params: {{rate_hz: 100}}
  - id: scale
    operator: pipeline.examples:Scale
    inputs: {{x: src/value}}
  - id: sink
    operator: pipeline.examples:Sink
    inputs: {{x: scale/y}}
    params: {{path: "{sink}"}}
""")
    r = subprocess.run([sys.executable, "-m", "pipeline", "chaos", str(g), "--duration", "24", "--every", "2",
                        "--cut", "11", "--seed", "3", "--run-dir", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads(r.stdout.strip().splitlines()[-1])["chaos"]
    kinds = [e["kind"] for e in report["events"]]
    assert "kill" in kinds and "cut" in kinds, kinds
    assert sum(report["restarts"].values()) >= kinds.count("kill")
    keys = {k["key"]: k for k in report["keys"]}
    assert keys["laundry/src/value"]["published"] > 500
    for k in keys.values():
        assert k["unaccounted"] == 0, k
        assert k["recorded"] + k["missed"] + k["lost_at_kill"] == k["published"]
    assert "every loss accounted for" in r.stdout
