"""The calling style every benchmark and evaluation shares (pipeline.measure) and their registration
as entry points (pipeline.plugins): help names the verb, the output ends with one JSON line, and a
verb loads no application it does not run."""

import json
import subprocess
import sys
import types

import pytest

from pipeline import measure
from pipeline.cli import main
from pipeline.plugins import BENCHES, EVALS, VERBS, registered


def test_entry_points_are_registered():
    assert {"wrinkles", "hems", "washer", "reach"} <= set(registered(EVALS))
    assert {"transport", "record", "monitor", "sim", "wrinkles", "washer", "control"} <= set(registered(BENCHES))
    assert {"sim", "hems", "experiment", "bench", "eval", "record", "replay"} <= set(registered(VERBS))


@pytest.mark.parametrize("kind,group", [("eval", EVALS), ("bench", BENCHES)])
def test_every_bench_and_eval_help_names_its_verb(kind, group, capsys):
    for name in registered(group):
        with pytest.raises(SystemExit) as ei:
            main([kind, name, "--help"])
        out = capsys.readouterr().out
        assert ei.value.code == 0 and out.startswith(f"usage: laundry {kind} {name} "), (name, out[:80])
        assert "--json-out" in out, name


def test_listing_and_unknown_name(capsys):
    with pytest.raises(SystemExit) as ei:
        main(["eval", "--help"])
    out = capsys.readouterr().out
    assert ei.value.code == 0 and "wrinkles" in out and "registered:" in out
    with pytest.raises(SystemExit) as ei:
        main(["bench", "no-such-bench"])
    assert ei.value.code == 2 and "invalid choice" in capsys.readouterr().err


def _module(common=("seed", "rows")):
    m = types.ModuleType("toy_eval", "A toy evaluation for the test.\n\nMore text.")
    m.COMMON = common
    m.add_arguments = lambda p: p.add_argument("--scale", type=float, default=2.0)

    def run(args):
        rows = [{"item": i, "value": args.scale * (args.seed + i)} for i in range(3)]
        if args.rows:
            for r in rows:
                print(f"row {r['item']}")
        return {"rows": rows, "total": sum(r["value"] for r in rows)}
    m.run = run
    return m


def test_execute_prints_a_table_and_ends_with_one_json_line(tmp_path, capsys):
    out_file = tmp_path / "r" / "out.json"
    assert measure.execute("eval", "toy", _module(), ["--seed", "1", "--rows", "--json-out", str(out_file)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[:3] == ["row 0", "row 1", "row 2"]
    assert lines[3].split() == ["item", "value"] and lines[4].split() == ["0", "2"]
    assert sum(line.startswith("{") for line in lines) == 1
    j = json.loads(lines[-1])
    assert j["eval"] == "toy" and j["total"] == 12.0 and len(j["rows"]) == 3
    assert out_file.read_text() == lines[-1] + "\n"


def test_common_options_are_the_same_everywhere(capsys):
    with pytest.raises(SystemExit):
        measure.execute("bench", "toy", _module(common=("repeats",)), ["--help"])
    out = capsys.readouterr().out
    assert out.startswith("usage: laundry bench toy ") and "--repeats N" in out and "--seed" not in out
    with pytest.raises(ValueError, match="unknown common options"):
        measure.build_parser("bench", "toy", _module(common=("speed",)))


def test_a_framework_verb_imports_no_application():
    code = ("import sys; from pipeline.cli import build_parser; build_parser(['validate']).parse_args(['validate']); "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'sim', 'operators', 'robot', 'evaluation'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    code = ("import sys; from pipeline.cli import build_parser; build_parser(['sim', 'generate', '--help'][:1]); "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'operators', 'robot', 'evaluation'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
