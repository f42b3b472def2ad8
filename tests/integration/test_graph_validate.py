"""`laundry validate`: every problem is named by file, line, node and field."""

import subprocess
import sys

import pytest

from pipeline.graph import GraphError, loads

GOOD = """\
name: ok
nodes:
  - id: src
    operator: pipeline.examples:Counter
    params: {rate_hz: 10}
  - id: scale
    operator: pipeline.examples:Scale
    inputs: {x: src/value}
"""


def problems(text):
    with pytest.raises(GraphError) as ei:
        loads(text, "g.yaml")
    return ei.value.problems


def test_good_graph_resolves_keys_and_types():
    g = loads(GOOD, "g.yaml")
    assert g.namespace == "laundry"
    rn = g.resolved["scale"]
    assert rn.inputs["x"][0].key == "laundry/src/value"
    assert rn.outputs["y"][0].key == "laundry/scale/y"
    assert g.resolved["src"].params == {"rate_hz": 10.0}


def test_syntax_error_has_line():
    (p,) = problems("name: x\nnodes:\n  - id: a\n    operator: [unclosed\n")
    assert p.startswith("g.yaml:") and "YAML syntax error" in p


def test_unknown_top_and_node_fields():
    ps = problems(GOOD.replace("name: ok", "name: ok\ncolour: red").replace("    params: {rate_hz: 10}",
                                                                           "    parms: {rate_hz: 10}"))
    assert any("g.yaml:2:" in p and "unknown top-level field 'colour'" in p for p in ps)
    assert any("node 'src'" in p and "unknown field 'parms'" in p and "g.yaml:6:" in p for p in ps)


def test_duplicate_id():
    ps = problems(GOOD + "  - id: src\n    operator: pipeline.examples:Counter\n")
    assert any("node 'src': duplicate id (first defined at line 3)" in p and "g.yaml:9:" in p for p in ps)


def test_input_names_missing_node_and_missing_output():
    ps = problems(GOOD.replace("x: src/value", "x: nosuch/value"))
    assert any("g.yaml:8:" in p and "node 'scale'" in p and "missing node 'nosuch'" in p for p in ps)
    ps = problems(GOOD.replace("x: src/value", "x: src/nothing"))
    assert any("missing output 'nothing' of node 'src'" in p for p in ps)


def test_operator_that_does_not_import():
    ps = problems(GOOD.replace("pipeline.examples:Scale", "no_such_module.sub:Thing"))
    assert any("g.yaml:7:" in p and "node 'scale'" in p and "does not import" in p and "no_such_module" in p
               for p in ps)
    ps = problems(GOOD.replace("pipeline.examples:Scale", "pipeline.examples:Nope"))
    assert any("has no 'Nope'" in p for p in ps)


def test_params_wrong_type_and_unknown():
    ps = problems(GOOD.replace("{rate_hz: 10}", "{rate_hz: fast, colour: 3}"))
    assert any("g.yaml:5:" in p and "param 'rate_hz'" in p and "expected float" in p for p in ps)
    assert any("unknown param 'colour'" in p for p in ps)


def test_input_of_another_message_type():
    text = GOOD + "  - id: img\n    operator: pipeline.examples:BytesSource\n" \
                  "  - id: bad\n    operator: pipeline.examples:Sink\n    inputs: {x: img/image}\n"
    ps = problems(text)
    assert any("node 'bad'" in p and "wants std_msgs/msg/Float64" in p and "sensor_msgs/msg/Image" in p
               for p in ps)


def test_restart_policy_checked():
    ps = problems(GOOD.replace("    inputs: {x: src/value}", "    inputs: {x: src/value}\n    restart: sometimes"))
    assert any("'restart' must be one of never, on-failure, always" in p for p in ps)


def test_set_override_typechecked():
    with pytest.raises(GraphError) as ei:
        loads(GOOD, "g.yaml", ["src.rate_hz=abc"])
    assert "param 'rate_hz'" in ei.value.problems[0]
    g = loads(GOOD, "g.yaml", ["src.rate_hz=33"])
    assert g.resolved["src"].params["rate_hz"] == 33.0


def test_cli_validate_exit_codes(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text(GOOD)
    bad = tmp_path / "bad.yaml"
    bad.write_text(GOOD.replace("src/value", "src/nothing"))
    ok = subprocess.run([sys.executable, "-m", "pipeline", "validate", str(good)], capture_output=True, text=True)
    assert ok.returncode == 0 and "ok (2 nodes, 1 edges" in ok.stdout
    ko = subprocess.run([sys.executable, "-m", "pipeline", "validate", str(bad)], capture_output=True, text=True)
    assert ko.returncode == 2 and f"{bad}:8:" in ko.stderr and "missing output 'nothing'" in ko.stderr
    missing = subprocess.run([sys.executable, "-m", "pipeline", "validate", str(tmp_path / "nope.yaml")],
                             capture_output=True, text=True)
    assert missing.returncode == 2 and "cannot read graph file" in missing.stderr


def test_graph_prints_text_and_mermaid(tmp_path):
    f = tmp_path / "g.yaml"
    f.write_text(GOOD)
    out = subprocess.run([sys.executable, "-m", "pipeline", "graph", str(f), "--format", "mermaid"],
                         capture_output=True, text=True, check=True).stdout
    assert "flowchart LR" in out and 'src -- "value" --> scale' in out
    out = subprocess.run([sys.executable, "-m", "pipeline", "graph", str(f)], capture_output=True, text=True,
                         check=True).stdout
    assert "<- x: laundry/src/value" in out


def test_every_verb_has_help(capsys):
    from pipeline.cli import build_parser

    verbs = list(build_parser()._subparsers._group_actions[0].choices)
    assert {"validate", "graph", "run", "ps", "demo", "bench", "record", "replay", "info", "recover"} <= set(verbs)
    for v in verbs:
        with pytest.raises(SystemExit) as ei:
            build_parser().parse_args([v, "--help"])
        assert ei.value.code == 0 and "usage: laundry" in capsys.readouterr().out, v
    r = subprocess.run([sys.executable, "-m", "pipeline", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "usage: laundry" in r.stdout


def test_default_graph_validates():
    from pathlib import Path

    from pipeline.graph import load

    g = load(Path(__file__).parents[2] / "pipeline.yaml")
    assert {"camera", "wrinkles", "executive", "controller", "driver"} <= {n.id for n in g.nodes}
    for other in (Path(__file__).parents[2] / "graphs").glob("*.yaml"):
        load(other)
