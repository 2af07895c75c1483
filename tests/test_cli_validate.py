"""`relaxfinger validate`: output, JSON, exit status and error reporting."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from cli_cases import run

from relaxfinger import __version__
from relaxfinger.cli import COMMANDS, _build_parser, main
from relaxfinger.model.params import JOINTS, MOMENT_ARMS


def _load_bad_catalogue():
    """BAD from test_problem.py (loaded by path: works whatever pytest's import mode)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_rf_test_problem_catalogue",
                                                  Path(__file__).with_name("test_problem.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.BAD


BAD = _load_bad_catalogue()  # the catalogue of bad files, with the key each must name

ROOT = Path(__file__).resolve().parents[1]
TABLE2 = str(ROOT / "problems" / "table2.toml")
CLOSING = str(ROOT / "problems" / "closing_opening.toml")


def test_validate_table2_text(capsys):
    code, out, err = run(capsys, "validate", TABLE2)
    assert code == 0, err
    assert err == ""
    assert "table2" in out
    assert "118.80" in out and "2.0735" in out  # deg and rad
    assert "0.500" in out and "0.350" in out and "0.150" in out  # N*mm
    assert "N·mm" in out
    for muscle in ("FDP", "FDS", "LU", "RI", "UI", "EDC", "TE", "ES", "RB", "UB"):
        assert f"{muscle} " in out
    assert "4.00" in out  # TE/DIP in mm
    assert "warnings" in out and "DIP 118.8°" in out and "PIP 118.8°" in out


def test_validate_many_postures_elides(capsys):
    code, out, err = run(capsys, "validate", CLOSING)
    assert code == 0, err
    assert "posture 0" in out and "posture 2" in out and "posture 299" in out
    assert "posture 150" not in out
    assert "294 postures elided" in out
    assert "0.371" in out and "2.263" in out and "9.361" in out  # gravity in N*mm at rest
    # within the usual range; only FDS/MCP's bowstring law passes its peak (MCP 80° > 75.6°)
    assert "warnings (1):" in out and "usual range" not in out and "FDS/MCP (MCP > 75.6°)" in out


def test_validate_json_file(capsys, tmp_path):
    dest = tmp_path / "v.json"
    code, out, err = run(capsys, "validate", TABLE2, "--json", str(dest))
    assert code == 0, err
    assert "table2" in out  # the readable text still goes to stdout
    doc = json.loads(dest.read_text())
    assert {"problem", "description", "postures", "warnings"} <= set(doc)
    assert doc["problem"] == "table2"
    (p,) = doc["postures"]
    assert set(p) >= {"index", "angles_rad", "mext_Nm", "moment_arms_m"}
    assert list(p["angles_rad"]) == list(JOINTS) and list(p["mext_Nm"]) == list(JOINTS)
    assert list(p["moment_arms_m"]) == list(MOMENT_ARMS) and len(p["moment_arms_m"]) == 13
    assert p["mext_Nm"] == pytest.approx({"DIP": 0.5e-3, "PIP": 0.35e-3, "MCP": 0.15e-3})
    assert p["angles_rad"] == pytest.approx({"DIP": 2.0735, "PIP": 2.0735, "MCP": 2.0735})
    assert any("DIP" in w for w in doc["warnings"]) and any("PIP" in w for w in doc["warnings"])


def test_validate_json_stdout_is_only_json(capsys):
    code, out, err = run(capsys, "validate", CLOSING, "--json", "-")
    assert code == 0, err
    doc = json.loads(out)  # nothing but the JSON document on stdout
    assert doc["problem"] == "closing_opening"
    assert len(doc["postures"]) == 300
    assert [p["index"] for p in doc["postures"]] == list(range(300))
    assert doc["postures"][0]["mext_Nm"]["MCP"] == pytest.approx(9.361e-3, abs=1e-6)
    assert "closing_opening" in err  # the readable text moved to stderr


def test_validate_json_unwritable(capsys, tmp_path):
    dest = tmp_path / "no" / "such" / "dir" / "v.json"
    code, out, err = run(capsys, "validate", TABLE2, "--json", str(dest))
    assert code == 2
    assert err.startswith("relaxfinger: error: ") and str(dest) in err
    assert err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.parametrize("case", sorted(BAD))
def test_validate_bad_file_exits_2(capsys, tmp_path, case):
    text, key, expected = BAD[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(text, encoding="utf-8")
    code, out, err = run(capsys, "validate", str(path))
    assert code == 2
    assert out == ""
    assert "Traceback" not in err
    assert err.count("\n") == 1, err
    assert err.startswith(f"relaxfinger: error: {path}: "), err
    if key is not None:
        assert f": {key}: " in err, err
    assert expected in err, err


def test_validate_bad_file_with_json_stdout(capsys, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\n[postures]\nangles = [[0, 0]]\n')
    code, out, err = run(capsys, "validate", str(path), "--json", "-")
    assert code == 2 and out == ""
    assert "postures.angles[0]" in err


def test_validate_missing_file(capsys, tmp_path):
    path = tmp_path / "missing.toml"
    code, out, err = run(capsys, "validate", str(path))
    assert code == 2 and out == ""
    assert err == f"relaxfinger: error: {path}: file not found\n"


def test_usage_errors_exit_2(capsys):
    assert main([]) == 2
    capsys.readouterr()
    code, out, err = run(capsys, "validate")
    assert code == 2 and "PROBLEM.toml" in err and "Traceback" not in err
    code, out, err = run(capsys, "frobnicate", TABLE2)
    assert code == 2 and "invalid choice" in err


def test_version_and_help(capsys):
    code, out, err = run(capsys, "--version")
    assert code == 0 and out.strip() == f"relaxfinger {__version__}"
    code, out, err = run(capsys, "--help")
    assert code == 0
    assert "validate" in out and "examples:" in out and "exit status" in out
    code, out, err = run(capsys, "validate", "--help")
    assert code == 0
    assert "--json" in out and "examples:" in out and "problems/table2.toml" in out


def test_parser_structure_is_extensible():
    parser = _build_parser()
    args = parser.parse_args(["validate", TABLE2, "--json", "-"])
    assert args.command == "validate" and args.json == "-"
    assert args._run is COMMANDS["validate"].run
    assert list(COMMANDS)[:2] == ["validate", "solve"]


def _subprocess(*argv, cwd=ROOT):
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    return subprocess.run([sys.executable, "-m", "relaxfinger", *argv], cwd=cwd,
                          capture_output=True, text=True, encoding="utf-8", env=env, timeout=120)


def test_subprocess_validate_ok():
    proc = _subprocess("validate", "problems/table2.toml", "--json", "-")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["problem"] == "table2" and len(doc["postures"][0]["moment_arms_m"]) == 13


def test_subprocess_validate_bad(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\n[postures]\nangles = [[0, 0, 0]]\n[load]\nkind = "wind"\n')
    proc = _subprocess("validate", str(path))
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip() == (
        f"relaxfinger: error: {path}: load.kind: expected one of moments, gravity, fingertip, got 'wind'"
    )


def test_bowstring_warning_in_validate_and_the_result_json(capsys, tmp_path):
    import json

    path = tmp_path / "w.toml"
    path.write_text('name = "w"\n[postures]\nunits = "deg"\nangles = [[10, 20, 76], [10, 20, 75]]\n', encoding="utf-8")
    code, out, err = run(capsys, "validate", path)
    assert code == 0 and "posture 0: FDS/MCP (MCP > 75.6°): past the peak" in out
    assert "posture 1" not in out.split("warnings")[-1]
    code, out, err = run(capsys, "validate", path, "--json", "-")
    assert [w for w in json.loads(out)["warnings"] if "bowstring" in w] == [
        "posture 0: FDS/MCP (MCP > 75.6°): past the peak θ = 2 atan(d/h) of the bowstring law "
        "r = h cos(θ/2) + d sin(θ/2), where the law is an extrapolation"]
    result = tmp_path / "r.json"
    code, out, err = run(capsys, "solve", path, "--json", result, "--quiet", "--no-certify")
    assert code == 0, err
    assert any(w.startswith("posture 0: FDS/MCP (MCP > 75.6°)") for w in json.loads(result.read_text())["warnings"])
