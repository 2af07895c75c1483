"""``[model] geometry = "myohand"``: MuJoCo's MyoHand as relaxfinger's geometry
(relaxfinger.io.myohand, docs/models.md), against independent derivations: MyoHand's
moment arms at full extension and its maximal forces as MuJoCo reports them, the arms
at random postures as finite differences of MuJoCo's actuator lengths, problem files
through load_problem and the CLI, and a certified solve whose equilibrium holds with
MyoHand's arms. Without MuJoCo and myo-sim only the message naming the extra is tested."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
from cli_cases import run

from relaxfinger.model.params import DEFAULT, MOMENT_ARMS, MUSCLES

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems" / "myohand_closing_opening.toml"
DEG = np.pi / 180.0
IDX = {name: k for k, name in enumerate(MOMENT_ARMS)}
JOINT = {"DIP": "md3_flexion_r", "PIP": "pm3_flexion_r", "MCP": "mcp3_flexion_r"}
# relaxfinger's arm <- (MyoHand's actuator, sign), as docs/models.md tabulates it.
MAPPING = {
    "FDP/DIP": ("FDP3_r", -1), "FDP/PIP": ("FDP3_r", -1), "FDP/MCP": ("FDP3_r", -1),
    "FDS/PIP": ("FDS3_r", -1), "FDS/MCP": ("FDS3_r", -1),
    "LU/MCP": ("LU_RB3_r", -1), "RB/PIP": ("LU_RB3_r", 1), "UI/MCP": ("UI_UB3_r", -1), "UB/PIP": ("UI_UB3_r", 1),
    "RI/MCP": ("RI3_r", -1), "TE/DIP": ("EDC3_r", 1), "ES/PIP": ("EDC3_r", 1), "EDC/MCP": ("EDC3_r", 1),
}
# MyoHand's moment arms (mm, MuJoCo's sign: negative flexes) at full extension, DIP/PIP/MCP,
# and its maximal forces (N), as docs/models.md gives them.
EXTENSION_MM = {"FDP3_r": (-2.66, -7.55, -8.46), "FDS3_r": (0.0, -7.03, -9.51), "LU_RB3_r": (0.0, 1.25, -2.99),
                "RI3_r": (0.0, 0.0, -3.36), "UI_UB3_r": (0.0, 1.29, -4.62), "EDC3_r": (3.06, 5.45, 9.37)}
FMAX_N = {"FDP": 212.4, "FDS": 258.8, "LU": 98.0, "RI": 61.2, "UI": 98.0, "EDC": 94.4}


@pytest.fixture(scope="module")
def hand():
    pytest.importorskip("mujoco")
    pytest.importorskip("myo_sim")
    from relaxfinger.io.myohand import MyoHand

    return MyoHand()


@pytest.fixture(scope="module")
def mj():
    """MyoHand as myo-sim builds it, for the test's own numbers (its compile warning is
    kept out of the working directory's MUJOCO_LOG.TXT)."""
    mujoco = pytest.importorskip("mujoco")
    myo_sim = pytest.importorskip("myo_sim")
    before = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda message: None)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            model, data = myo_sim.load("myohand")
    finally:
        mujoco.set_mju_user_warning(before)
    return mujoco, model, data


def _write(tmp_path, body: str, name: str = "m.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(body), encoding="utf-8")
    return path


# --------------------------------------------------------------------------- MyoHand itself


def test_the_arms_at_full_extension_are_myohands_table(hand):
    arms_mm = hand.arms(np.zeros((1, 3)))[0] * 1e3
    for name, (actuator, sign) in MAPPING.items():
        joint = ("DIP", "PIP", "MCP").index(name.split("/")[1])
        assert arms_mm[IDX[name]] == pytest.approx(sign * EXTENSION_MM[actuator][joint], abs=0.01), name


def test_the_maximal_forces_are_myohands(hand):
    assert hand.fmax.tolist() == [FMAX_N[m] for m in MUSCLES]
    assert hand.source.startswith("MyoHand (myo-sim ") and ", MuJoCo " in hand.source


def _finite_difference_arms(mj, theta, h=1e-6):
    """The derivative d (actuator length) / d q at the postures theta (n, 3) rad, by central
    differences of MuJoCo's actuator_length, mapped to relaxfinger's arms with MAPPING's signs."""
    mujoco, model, data = mj
    qadr = {j: model.joint(name).qposadr[0] for j, name in JOINT.items()}
    out = np.empty((len(theta), len(MOMENT_ARMS)))
    for k, posture in enumerate(theta):
        for name, (actuator, sign) in MAPPING.items():
            joint = name.split("/")[1]
            lengths = []
            for step in (h, -h):
                data.qpos[:] = model.qpos0
                data.qpos[[qadr["DIP"], qadr["PIP"], qadr["MCP"]]] = posture
                data.qpos[qadr[joint]] += step
                mujoco.mj_fwdPosition(model, data)
                lengths.append(data.actuator_length[model.actuator(actuator).id])
            out[k, IDX[name]] = sign * (lengths[0] - lengths[1]) / (2 * h)
    return out


def test_the_middle_finger_part_has_the_whole_models_moment_arms(hand, mj):
    """Only what the six tendons need is compiled (middle_finger_model): its arms
    are those of the whole MyoHand, mj_fwdPosition's actuator moments, to rounding."""
    mujoco, model, data = mj
    qadr = [model.joint(JOINT[j]).qposadr[0] for j in ("DIP", "PIP", "MCP")]
    theta = np.random.default_rng(11).uniform(0.0, np.pi / 2, (40, 3))
    moment = np.zeros((model.nu, model.nv))
    whole = np.empty((len(theta), len(MOMENT_ARMS)))
    for k, posture in enumerate(theta):
        data.qpos[:] = model.qpos0
        data.qpos[qadr] = posture
        mujoco.mj_fwdPosition(model, data)
        mujoco.mju_sparse2dense(moment, data.actuator_moment, data.moment_rownnz, data.moment_rowadr,
                                data.moment_colind)
        for name, (actuator, sign) in MAPPING.items():
            dof = model.joint(JOINT[name.split("/")[1]]).dofadr[0]
            whole[k, IDX[name]] = sign * moment[model.actuator(actuator).id, dof]
    np.testing.assert_allclose(hand.arms(theta), whole, rtol=0, atol=1e-14)


def test_the_arms_at_random_postures_are_the_derivatives_of_myohands_tendon_lengths(hand, mj):
    theta = np.random.default_rng(7).uniform(0.02, np.pi / 2 - 0.02, (12, 3))
    np.testing.assert_allclose(hand.arms(theta), _finite_difference_arms(mj, theta), rtol=0, atol=1e-7)


def test_myohand_prints_nothing_and_leaves_no_log(capfd, tmp_path, monkeypatch):
    pytest.importorskip("mujoco")
    pytest.importorskip("myo_sim")
    from relaxfinger.io.myohand import MyoHand

    monkeypatch.chdir(tmp_path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        MyoHand()
    out, err = capfd.readouterr()
    assert (out, err) == ("", "")
    assert not [str(w.message) for w in caught]
    assert not list(tmp_path.iterdir())  # MuJoCo's MUJOCO_LOG.TXT


# --------------------------------------------------------------------------- problem files


def test_a_problem_file_takes_myohands_arms_and_forces_under_its_own_fmax(hand, tmp_path):
    from relaxfinger.io.problem import load_problem

    path = _write(tmp_path, """
        name = "m"
        [postures]
        trajectory = { kind = "closing_opening", n = 300, max_flexion_deg = [70, 90, 80] }
        [model]
        geometry = "myohand"
        fmax = { LU = 12.0 }
    """)
    p = load_problem(path)
    assert p.arms is not None
    np.testing.assert_array_equal(p.arms, hand.arms(p.theta))
    np.testing.assert_array_equal(p.moment_arms_m, p.arms)
    expected = [12.0 if m == "LU" else FMAX_N[m] for m in MUSCLES]
    assert p.params.fmax.tolist() == expected
    assert p.geometry.kind == "myohand" and p.geometry.source == hand.source == p.geometry.fmax_from
    # MyoHand's UI_UB3_r flexes the PIP from PIP ≈ 64° on: UB/PIP is negative there, kept.
    (line,) = [w for w in p.warnings if "UB/PIP" in w]
    assert line == ("postures 95–204: MyoHand's UB/PIP is negative (down to −0.611 mm): UI_UB3_r flexes the PIP "
                    "there, and relaxfinger takes it as MyoHand has it")
    neg = np.flatnonzero(p.arms[:, IDX["UB/PIP"]] < 0)
    assert neg.tolist() == list(range(95, 205))
    assert p.theta[95, 1] / DEG == pytest.approx(63.6, abs=0.1)
    assert not [w for w in p.warnings if "UI/MCP" in w]  # MCP up to 80°: UI flexes it throughout


def test_the_shipped_myohand_problem_loads(hand):
    from relaxfinger.io.problem import load_problem

    p = load_problem(PROBLEM)
    assert p.n == 300 and p.geometry.kind == "myohand" and p.load_kind == "gravity"
    assert p.params.fmax.tolist() == [FMAX_N[m] for m in MUSCLES]
    assert np.degrees(p.theta.max(axis=0)) == pytest.approx([70.0, 90.0, 80.0], abs=0.01)  # n even: near the peak
    assert len(p.warnings) == 1 and p.warnings[0].startswith("postures 95–204: MyoHand's UB/PIP")


def test_an_mcp_near_90_degrees_gets_the_ui_warning(hand, tmp_path):
    from relaxfinger.io.problem import load_problem

    path = _write(tmp_path, """
        name = "m"
        [postures]
        units = "deg"
        angles = [[0, 0, 0], [0, 0, 90], [10, 20, 90], [0, 0, 0]]
        [model]
        geometry = "myohand"
    """)
    p = load_problem(path)
    assert p.arms is not None
    (line,) = [w for w in p.warnings if "UI/MCP" in w]
    low = p.arms[1:3, IDX["UI/MCP"]].min() * 1e3
    assert low < 0
    assert line == (f"postures 1–2: MyoHand's UI/MCP is negative (down to {low:.3f} mm): UI_UB3_r extends the "
                    "MCP there, and relaxfinger takes it as MyoHand has it").replace("-", "−")


def test_a_posture_outside_myohands_range_is_an_error_naming_it(hand, tmp_path, capsys):
    from relaxfinger.io.problem import ProblemError, load_problem

    path = _write(tmp_path, """
        name = "m"
        [postures]
        units = "deg"
        angles = [[0, 0, 0], [10, 20, 30], [10, 95, 30]]
        [model]
        geometry = "myohand"
    """)
    with pytest.raises(ProblemError) as err:
        load_problem(path)
    assert err.value.key == "postures"
    assert err.value.detail == "posture 2: PIP 95.0° is outside MyoHand's range 0…90° (pm3_flexion_r)"
    code, out, text = run(capsys, "validate", path)
    assert code == 2 and out == ""
    assert text.splitlines() == [f"relaxfinger: error: {path}: postures: posture 2: PIP 95.0° is outside "
                                 "MyoHand's range 0…90° (pm3_flexion_r)"]


def test_a_negative_angle_is_outside_myohands_range(hand, tmp_path):
    from relaxfinger.io.problem import ProblemError, load_problem

    path = _write(tmp_path, """
        name = "m"
        [postures]
        units = "deg"
        angles = [[-10, 0, 0]]
        [model]
        geometry = "myohand"
    """)
    with pytest.raises(ProblemError, match="posture 0: DIP −10.0° is outside MyoHand's range 0…90° "
                                           r"\(md3_flexion_r\)"):
        load_problem(path)


def test_the_range_ends_themselves_are_inside(hand, tmp_path):
    from relaxfinger.io.problem import load_problem

    path = _write(tmp_path, """
        name = "m"
        [postures]
        units = "deg"
        angles = [[0, 0, 0], [90, 90, 90]]
        [model]
        geometry = "myohand"
    """)
    assert load_problem(path).n == 2


# --------------------------------------------------------------------------- a solve


def test_a_solve_with_myohands_geometry_is_certified_and_balances_with_its_arms(hand, tmp_path):
    from relaxfinger.certificate.check import joint_moments
    from relaxfinger.io.problem import load_problem
    from relaxfinger.pipeline import solve

    # A fingertip force on a finger in postures where MyoHand's UB/PIP is negative (the
    # middle two) and where it is not.
    path = _write(tmp_path, """
        name = "m"
        [postures]
        units = "deg"
        angles = [[10, 20, 15], [50, 64, 57], [60, 80, 70], [30, 40, 30]]
        [load]
        kind = "fingertip"
        force = [0.0, 1.0]
        [model]
        geometry = "myohand"
    """)
    p = load_problem(path)
    assert p.arms is not None
    assert (p.arms[1:3, IDX["UB/PIP"]] < 0).all() and (p.arms[[0, 3], IDX["UB/PIP"]] > 0).all()
    result = solve(p)
    assert result.counts["optimal"] == p.n
    force = np.array([q.force_N for q in result.postures])
    beta = np.array([q.beta for q in result.postures])
    for q in result.postures:
        assert q.gap is not None and q.gap <= 1e-6
        np.testing.assert_array_equal(q.moment_arms_m, hand.arms(p.theta[q.index : q.index + 1])[0])
    assert np.abs(force).max() > 1.0  # the load needs the muscles
    beta = np.nan_to_num(beta, nan=0.0)
    moments = joint_moments(p.theta, force, beta, p.params, arms=hand.arms(p.theta))
    np.testing.assert_allclose(moments + p.mext, 0.0, atol=1e-8)
    # The law's arms would not balance these forces: the solve used MyoHand's.
    law = joint_moments(p.theta, force, beta, DEFAULT.replace(fmax=p.params.fmax))
    assert np.abs(law + p.mext).max() > 1e-4


# --------------------------------------------------------------------------- without the packages


def test_without_mujoco_the_message_names_the_extra(tmp_path):
    path = _write(tmp_path, """
        name = "m"
        [postures]
        angles = [[0.1, 0.2, 0.3]]
        [model]
        geometry = "myohand"
    """)
    code = ("import sys; sys.modules['mujoco'] = None\n"
            "from relaxfinger.cli import main\n"
            "sys.exit(main(['validate', sys.argv[1]]))")
    proc = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert proc.stderr.splitlines() == [f"relaxfinger: error: {path}: model.geometry: geometry \"myohand\" needs "
                                        "MuJoCo and MyoSuite's models: pip install \"relaxfinger[myo]\""]


# --------------------------------------------------------------------------- docs/models.md's numbers


def _doc_rows(first_cell: str) -> list[list[str]]:
    """The cells of docs/models.md's table rows whose first cell is in ``first_cell``."""
    text = (ROOT / "docs" / "models.md").read_text(encoding="utf-8")
    rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in text.splitlines()
            if line.startswith("|")]
    return [r for r in rows if r[0] in first_cell]


def _number(cell: str) -> float:
    return float(cell.replace("\u2212", "-").replace("+", ""))


def test_docs_mapping_table_is_myohands_and_the_laws(hand):
    """Every row of the mapping table: the actuator and sign relaxfinger uses, MyoHand's
    arm at full extension (MuJoCo's sign) and the law's at 0°."""
    from relaxfinger.io.myohand import MYOHAND_MAP
    from relaxfinger.model.geometry import moment_arms

    rows = _doc_rows(MOMENT_ARMS)
    assert sorted(r[0] for r in rows) == sorted(MOMENT_ARMS)
    ours = hand.arms(np.zeros((1, 3)))[0] * 1e3
    law = moment_arms(np.zeros(3), DEFAULT) * 1e3
    for name, actuator, sign, myo_mm, law_mm in rows:
        want_actuator, want_sign = MYOHAND_MAP[name]
        assert actuator.split("`")[1] == want_actuator, name
        assert (1 if sign == "+" else -1) == want_sign, name
        # MuJoCo's value is relaxfinger's arm times the sign.
        assert _number(myo_mm) == pytest.approx(want_sign * ours[IDX[name]], abs=0.005), name
        assert _number(law_mm) == pytest.approx(law[IDX[name]], abs=0.05), name


def test_docs_force_table_is_myohands_and_the_defaults(hand):
    rows = _doc_rows(MUSCLES)
    assert [r[0] for r in rows] == list(MUSCLES)
    for i, (muscle, _, myo_n, default_n) in enumerate(rows):
        assert _number(myo_n) == hand.fmax[i] and _number(default_n) == DEFAULT.fmax[i], muscle


def test_docs_sign_changes_are_myohands(hand):
    """The angles where UB/PIP and UI/MCP turn negative, and their least values at 90°,
    as docs/models.md states them (to the digits it prints)."""
    text = (ROOT / "docs" / "models.md").read_text(encoding="utf-8")
    grid = np.radians(np.linspace(0.0, 90.0, 9001))  # 0.01° steps
    for arm, joint, onset, least in (("UB/PIP", 1, "PIP ≈ 63.3°", "−0.61 mm"), ("UI/MCP", 2, "MCP ≈ 82.8°",
                                                                                     "−0.75 mm")):
        theta = np.zeros((grid.size, 3))
        theta[:, joint] = grid
        values = hand.arms(theta)[:, IDX[arm]]
        first = np.degrees(grid[np.flatnonzero(values < 0)[0]])
        assert f"{onset} on" in text and f"{least} at 90°" in text
        assert round(first, 1) == float(onset.split("≈ ")[1].rstrip("°")), arm
        assert round(values[-1] * 1e3, 2) == _number(least.split(" ")[0]), arm


_NEGATIVE_UB = """
    name = "m"
    [postures]
    units = "deg"
    angles = [[10, 20, 15], [50, 64, 57], [60, 80, 70]]
    [load]
    kind = "fingertip"
    force = [0.0, 1.0]
    [model]
    geometry = "myohand"
"""


def test_other_methods_agree_with_the_certificate_where_myohands_arm_is_negative(hand, tmp_path):
    """A second and a third method on MyoHand's arms (UB/PIP negative at postures 1, 2):
    the lifted method finds the certified optimum, and no SLSQP start goes below the
    proven lower bound."""
    from relaxfinger.io.problem import load_problem
    from relaxfinger.methods.base import NlpOptions, Options
    from relaxfinger.pipeline import solve

    p = load_problem(_write(tmp_path, _NEGATIVE_UB))
    certified = solve(p)
    lifted = solve(p, "lifted")
    slsqp = solve(p, "slsqp", Options(nlp=NlpOptions(starts=8, seed=1)), certify=False)
    for k in range(p.n):
        a = certified.postures[k]
        assert a.status == "optimal" and a.gap is not None and a.gap <= 1e-6
        assert lifted.postures[k].cost == pytest.approx(a.cost, rel=1e-8)
        best = min(r["cost"] for r in slsqp.multistart[k] if r["success"] and r["feasible"])
        assert best >= a.lower_bound * (1 - 1e-9)


def test_explain_keeps_myohands_arms(hand, tmp_path):
    from relaxfinger.io.problem import load_problem
    from relaxfinger.pipeline import solve
    from relaxfinger.studies.explain import explain

    p = load_problem(_write(tmp_path, _NEGATIVE_UB))
    text, facts = explain(p, 2)
    one = facts["result"].postures[0]
    assert one.moment_arms_m[IDX["UB/PIP"]] == p.arms[2, IDX["UB/PIP"]] < 0
    assert one.cost == pytest.approx(solve(p).postures[2].cost, rel=1e-9)
    assert "posture 2" in text


# --------------------------------------------------------------------------- sources and the working folder


def test_a_myohand_problem_leaves_no_log_in_the_working_folder(hand, tmp_path, monkeypatch, capfd):
    """Loading the shipped problem (MyoHand built, its arms at 300 postures) and a
    MuJoCo warning raised meanwhile: nothing printed, no MUJOCO_LOG.TXT where the user is."""
    import mujoco

    from relaxfinger.io.myohand import _quiet
    from relaxfinger.io.problem import load_problem

    monkeypatch.chdir(tmp_path)
    assert load_problem(PROBLEM).n == 300
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><joint/><geom size='1'/></body></worldbody>"
                                           "</mujoco>")
    data = mujoco.MjData(model)
    data.qpos[0] = np.nan
    with _quiet(mujoco):
        mujoco.mj_checkPos(model, data)  # a C-level warning: its default handler would write the log
    assert data.warning[mujoco.mjtWarning.mjWARN_BADQPOS].number == 1
    assert capfd.readouterr() == ("", "")
    assert not list(tmp_path.iterdir())
    assert not (ROOT / "MUJOCO_LOG.TXT").exists()  # none committed either


def test_the_sources_cite_myohand_where_its_values_are_used(hand, tmp_path):
    from relaxfinger.io.problem import load_problem
    from relaxfinger.render.report import source_of

    p = load_problem(PROBLEM)
    cited = f"{hand.source}, the MyoSim model of Wang et al. 2022 in MyoSuite (Caggiano et al. 2022)"
    assert source_of(p, "fmax") == f"{cited}: its actuators' maximal forces"
    assert source_of(p, "moment_arms") == f"{cited}: its actuators' moment arms at each posture"
    assert source_of(p, "l0").startswith("FDP, FDS: Brand et al. 1981")  # MyoHand brings no l0
    path = _write(tmp_path, """
        name = "m"
        [postures]
        angles = [[0.1, 0.2, 0.3]]
        [model]
        geometry = "myohand"
        fmax = { LU = 12.0 }
    """)
    assert source_of(load_problem(path), "fmax") == f"the problem's own value ([model]) for LU; the others: {cited}: " \
                                                    "its actuators' maximal forces"


def test_the_committed_myohand_report_cites_myohand_not_chao():
    md = (ROOT / "reports" / "myohand" / "report.md").read_text(encoding="utf-8")
    sources = md[md.index("Sources:"):md.index("Joint angles")]
    (fmax,) = [ln for ln in sources.splitlines() if ln.startswith("- `fmax`")]
    (arms,) = [ln for ln in sources.splitlines() if ln.startswith("- `moment_arms`")]
    assert "MyoHand (myo-sim" in fmax and "Chao" not in fmax
    assert "MyoHand (myo-sim" in arms and "An et al." not in arms
