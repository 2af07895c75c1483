"""Postures from an OpenSim motion file (`[postures] mot = {...}`), and its bad inputs."""

from __future__ import annotations

import numpy as np
import pytest

from relaxfinger.cli import main
from relaxfinger.io.problem import ProblemError, load_problem

MOT_COLUMNS = ("time", "dip_flexion", "pip_flexion", "mcp_flexion", "wrist_flexion")


def write_mot(path, n=12, in_degrees=True, names=MOT_COLUMNS):
    k = np.arange(n)
    s = np.sin(np.pi * k / (n - 1)) ** 2
    peak = np.array([70.0, 100.0, 80.0]) if in_degrees else np.radians([70.0, 100.0, 80.0])
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(f"finger_motion\nversion=1\nnRows={n}\nnColumns={len(names)}\n"
                 f"inDegrees={'yes' if in_degrees else 'no'}\nendheader\n")
        fh.write("\t".join(names) + "\n")
        for i in range(n):
            fh.write("\t".join([f"{0.1 * i:.3f}", *(f"{v:.10g}" for v in s[i] * peak), "0"]) + "\n")
    return s[:, None] * np.radians([70.0, 100.0, 80.0])


def problem_text(columns='["dip_flexion", "pip_flexion", "mcp_flexion"]', file="motion.mot", extra=""):
    return f'name = "mot_demo"\n[postures]\n{extra}mot = {{ file = "{file}", columns = {columns} }}\n'


@pytest.mark.parametrize("in_degrees", [True, False])
def test_angles_from_a_mot_file(tmp_path, in_degrees):
    expected = write_mot(tmp_path / "motion.mot", in_degrees=in_degrees)
    (tmp_path / "p.toml").write_text(problem_text(), encoding="utf-8")
    problem = load_problem(tmp_path / "p.toml")
    assert problem.n == 12
    np.testing.assert_allclose(problem.theta, expected, rtol=1e-9, atol=1e-12)


def test_columns_are_taken_by_name_in_the_order_given(tmp_path):
    """Columns in another order than DIP, PIP, MCP, and an extra one: each joint takes
    the column its name says."""
    rows = [(0.0, 10.0, 99.0, 20.0, 30.0), (0.1, 11.0, 99.0, 21.0, 31.0)]
    text = ("m\nversion=1\nnRows=2\nnColumns=5\ninDegrees=yes\nendheader\n"
            "time\tmcp_flexion\twrist_flexion\tdip_flexion\tpip_flexion\n"
            + "".join("\t".join(str(v) for v in r) + "\n" for r in rows))
    (tmp_path / "motion.mot").write_text(text, encoding="utf-8")
    (tmp_path / "p.toml").write_text(problem_text(), encoding="utf-8")
    theta = np.degrees(load_problem(tmp_path / "p.toml").theta)
    np.testing.assert_allclose(theta, [[20.0, 30.0, 10.0], [21.0, 31.0, 11.0]], rtol=1e-12)


@pytest.mark.parametrize("columns, file, body, extra, key", [
    ('["dip", "pip_flexion", "mcp_flexion"]', "motion.mot", None, "", "'dip'"),
    ('["dip_flexion", "pip_flexion"]', "motion.mot", None, "", "three column names"),
    ('["dip_flexion", "pip_flexion", "mcp_flexion"]', "absent.mot", None, "", "absent.mot"),
    ('["dip_flexion", "pip_flexion", "mcp_flexion"]', "motion.mot", "time\tdip_flexion\n0\t1\n", "", "endheader"),
    ('["dip_flexion", "pip_flexion", "mcp_flexion"]', "motion.mot", None, 'units = "deg"\n', "inDegrees"),
])
def test_bad_mot_inputs_exit_2(tmp_path, capsys, columns, file, body, extra, key):
    write_mot(tmp_path / "motion.mot")
    if body is not None:
        (tmp_path / "motion.mot").write_text(body, encoding="utf-8")
    (tmp_path / "p.toml").write_text(problem_text(columns, file, extra), encoding="utf-8")
    with pytest.raises(ProblemError):
        load_problem(tmp_path / "p.toml")
    out = tmp_path / "out"
    assert main(["report", str(tmp_path / "p.toml"), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("relaxfinger: error:") and "p.toml" in err and key in err and "Traceback" not in err
    assert not out.exists()
