"""MuJoCo's MyoHand as relaxfinger's geometry: ``[model] geometry = "myohand"``.

MyoHand (Wang et al. 2022, the MyoSim models of MyoSuite, Caggiano et al. 2022) routes
each muscle of the middle finger along one tendon path; MuJoCo gives, at any posture,
each actuator's moment arm about each joint (m, negative where it flexes). relaxfinger
takes its 13 moment arms from six of those actuators (:data:`MYOHAND_MAP`) at every
posture, and its six maximal forces from theirs (docs/models.md). MuJoCo and MyoHand's
model files come from the optional extra ``myo`` (``pip install "relaxfinger[myo]"``).
"""

from __future__ import annotations

import contextlib
import threading
import warnings
from collections.abc import Iterator, Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from ..model.params import JOINTS, MOMENT_ARM_JOINT, MOMENT_ARMS, MUSCLES
from ..model.problem import index_runs
from .geometry import MAX_ARM_M, GeometryError

__all__ = ["MYOHAND_CITATION", "MYOHAND_MAP", "MYOHAND_JOINTS", "MYOHAND_ABDUCTION", "MYOHAND_MUSCLES",
           "RANGE_SLACK_RAD", "MyoHand", "middle_finger_model", "myohand_geometry", "sign_warnings"]

#: Whose model MyoHand is, as the report's sources cite it (docs/models.md).
MYOHAND_CITATION = "the MyoSim model of Wang et al. 2022 in MyoSuite (Caggiano et al. 2022)"
#: relaxfinger's moment arm -> (MyoHand's actuator, sign): the arm is ``sign`` times the
#: actuator's moment arm about the arm's joint (:data:`~relaxfinger.model.params.MOMENT_ARM_JOINT`).
#: MuJoCo's arms are negative where they flex; relaxfinger's flexor arms are positive
#: lengths that flex and its extensor bands' positive lengths that extend, hence the signs.
#: MyoHand's intrinsics each have one tendon acting at the MCP and (LU_RB3_r, UI_UB3_r) the
#: PIP: it gives relaxfinger's MCP arm of the muscle and the PIP arm of its lateral band.
MYOHAND_MAP: Mapping[str, tuple[str, int]] = MappingProxyType({
    "FDP/DIP": ("FDP3_r", -1), "FDP/PIP": ("FDP3_r", -1), "FDP/MCP": ("FDP3_r", -1),
    "FDS/PIP": ("FDS3_r", -1), "FDS/MCP": ("FDS3_r", -1),
    "LU/MCP": ("LU_RB3_r", -1), "RB/PIP": ("LU_RB3_r", +1),
    "UI/MCP": ("UI_UB3_r", -1), "UB/PIP": ("UI_UB3_r", +1),
    "RI/MCP": ("RI3_r", -1),
    "TE/DIP": ("EDC3_r", +1), "ES/PIP": ("EDC3_r", +1), "EDC/MCP": ("EDC3_r", +1),
})
#: MyoHand's flexion joints of the middle finger, in relaxfinger's JOINTS order (DIP, PIP, MCP).
MYOHAND_JOINTS: tuple[str, ...] = ("md3_flexion_r", "pm3_flexion_r", "mcp3_flexion_r")
#: MyoHand's MCP abduction of the middle finger, held at 0 (relaxfinger's finger is planar).
MYOHAND_ABDUCTION = "mcp3_abduction_r"
#: relaxfinger's muscle -> MyoHand's actuator whose maximal force it takes.
MYOHAND_MUSCLES: Mapping[str, str] = MappingProxyType({
    "FDP": "FDP3_r", "FDS": "FDS3_r", "LU": "LU_RB3_r", "RI": "RI3_r", "UI": "UI_UB3_r", "EDC": "EDC3_r"})
#: Slack (rad) on MyoHand's joint ranges, for angles that round-trip through degrees.
RANGE_SLACK_RAD = 1e-9
_INSTALL = 'geometry "myohand" needs MuJoCo and MyoSuite\'s models: pip install "relaxfinger[myo]"'
#: The one message MyoHand's model gives when myo-sim composes it (its parts are attached
#: without a name prefix); it says nothing about the geometry.
_EMPTY_PREFIX = "Attaching a spec with an empty prefix"


def middle_finger_model(mujoco: Any, spec: Any) -> Any:
    """The compiled part of MyoHand's ``spec`` (a ``mujoco.MjSpec``) that the middle
    finger's six tendons need: their actuators (:data:`MYOHAND_MUSCLES`) and tendons, the
    bodies their paths pass (sites, wrapping geoms) and those bodies' ancestors; no
    visual meshes, contacts, equality constraints or keyframes. The moment arms are those
    of the whole model (they depend only on the tendons' paths, tests/test_myohand.py
    checks them against the whole model's finite differences), at a third of its cost
    per posture."""
    wanted = set(MYOHAND_MUSCLES.values())
    tendons = {a.target for a in spec.actuators if a.name in wanted}
    for element in [a for a in spec.actuators if a.name not in wanted] + \
            [t for t in spec.tendons if t.name not in tendons] + \
            [g for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH] + list(spec.meshes) + \
            list(spec.equalities) + list(spec.keys) + list(spec.excludes) + list(spec.pairs):
        spec.delete(element)
    needed = _path_bodies(mujoco, spec.compile())

    def prune(body: Any) -> None:
        for child in list(body.bodies):
            if child.name in needed:
                prune(child)
            else:
                spec.delete(child)

    prune(spec.worldbody)
    return spec.compile()


def _path_bodies(mujoco: Any, model: Any) -> set[str]:
    """The names of the bodies the tendons of ``model`` pass (sites and wrapping geoms),
    of those of the finger's joints, and of all their ancestors."""
    wrap = mujoco.mjtWrap
    bodies = {int(model.site_bodyid[i]) if t == wrap.mjWRAP_SITE else int(model.geom_bodyid[i])
              for t, i in zip(model.wrap_type, model.wrap_objid, strict=True)
              if t in (wrap.mjWRAP_SITE, wrap.mjWRAP_SPHERE, wrap.mjWRAP_CYLINDER)}
    bodies |= {int(model.jnt_bodyid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)])
               for name in (*MYOHAND_JOINTS, MYOHAND_ABDUCTION)}
    names = set()
    for b in bodies:
        while b > 0:
            names.add(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b))
            b = int(model.body_parentid[b])
    return names


#: One build or evaluation of MyoHand at a time holds MuJoCo's process-wide warning
#: handler, so that two threads cannot restore each other's handler too early.
_HANDLER_LOCK = threading.RLock()


@contextlib.contextmanager
def _quiet(mujoco: Any) -> Iterator[None]:
    """Keep MuJoCo's messages out of the user's terminal and folder: composing MyoHand
    gives a Python UserWarning about the empty prefix, and MuJoCo's default log handler
    prints each C-level warning or error to stderr and appends it to a MUJOCO_LOG.TXT
    in the working directory. For the duration (process-wide, under a lock) a user
    warning handler drops the warnings and, where MuJoCo has its log configuration
    (3.17 and later), the default handler writes neither to the console nor to a file;
    both are restored after."""
    config = getattr(mujoco, "MjLogConfig", None)
    with _HANDLER_LOCK:
        before = mujoco.get_mju_user_warning()
        before_log = config.get() if config is not None else None
        mujoco.set_mju_user_warning(lambda message: None)
        if config is not None:
            silent = config.get()
            silent.logto_file = silent.logto_console = False
            silent.set()
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message=_EMPTY_PREFIX)
                yield
        finally:
            if before_log is not None:
                before_log.set()
            mujoco.set_mju_user_warning(before)


class MyoHand:
    """MyoHand built once (MuJoCo compiles it from myo-sim's files, ~1 s): its moment
    arms at any postures (:meth:`arms`), the maximal forces of relaxfinger's six muscles
    (:attr:`fmax`, N, MUSCLES order), the flexion ranges of the three joints
    (:attr:`ranges`, (3, 2) rad, JOINTS order) and the package versions
    (:attr:`versions`). Raises :class:`~relaxfinger.io.geometry.GeometryError` without
    the packages, or when MyoHand lacks a joint or an actuator relaxfinger needs."""

    def __init__(self) -> None:
        try:
            import mujoco
            import myo_sim
        except ImportError:
            raise GeometryError(_INSTALL, "model.geometry") from None
        self._mujoco = mujoco
        with _quiet(mujoco):
            self._model = middle_finger_model(mujoco, myo_sim.load_spec("myohand"))
            self._data = mujoco.MjData(self._model)
        self.versions: dict[str, str] = {"myo-sim": str(myo_sim.__version__), "MuJoCo": str(mujoco.__version__)}
        model = self._model
        joints = [self._id(mujoco.mjtObj.mjOBJ_JOINT, "joint", name) for name in MYOHAND_JOINTS]
        self._qpos = np.array([model.jnt_qposadr[j] for j in joints])
        self._dof = np.array([model.jnt_dofadr[j] for j in joints])
        self._abduction = int(model.jnt_qposadr[self._id(mujoco.mjtObj.mjOBJ_JOINT, "joint", MYOHAND_ABDUCTION)])
        self.ranges = np.array([model.jnt_range[j] for j in joints], dtype=float)
        actuator = mujoco.mjtObj.mjOBJ_ACTUATOR
        muscles = [self._id(actuator, "actuator", MYOHAND_MUSCLES[m]) for m in MUSCLES]
        self.fmax = np.array([model.actuator_gainprm[i][2] for i in muscles], dtype=float)
        if not np.all(np.isfinite(self.fmax) & (self.fmax > 0)):  # MuJoCo's "force < 0: from scale"
            raise GeometryError(f"MyoHand's maximal forces {self.fmax.tolist()} N are not all given "
                                f"({', '.join(MYOHAND_MUSCLES.values())})", "model.geometry")
        # Per relaxfinger arm: the row of its actuator, the column of its joint's dof, its sign.
        self._rows = np.array([self._id(actuator, "actuator", MYOHAND_MAP[a][0]) for a in MOMENT_ARMS])
        self._cols = self._dof[list(MOMENT_ARM_JOINT)]
        self._signs = np.array([MYOHAND_MAP[a][1] for a in MOMENT_ARMS], dtype=float)

    def _id(self, kind: Any, what: str, name: str) -> int:
        i = int(self._mujoco.mj_name2id(self._model, kind, name))
        if i < 0:  # another myo-sim's MyoHand, named otherwise
            raise GeometryError(f"{self.source} has no {what} {name}", "model.geometry")
        return i

    @property
    def source(self) -> str:
        """'MyoHand (myo-sim 0.2.4, MuJoCo 3.17.0)': the model and the packages' versions."""
        return "MyoHand (" + ", ".join(f"{k} {v}" for k, v in self.versions.items()) + ")"

    def arms(self, theta) -> np.ndarray:
        """The 13 moment arms of relaxfinger (n, 13) m, MOMENT_ARMS order, at the postures
        ``theta`` (n, 3) rad [DIP, PIP, MCP]: MyoHand's actuator moments (MuJoCo's
        ``actuator_moment``, as ``mj_fwdPosition`` computes it) with :data:`MYOHAND_MAP`'s signs,
        MCP abduction at 0 and MyoHand's other joints at their reference posture."""
        mujoco, model, data = self._mujoco, self._model, self._data
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        moment = np.zeros((model.nu, model.nv))
        out = np.empty((theta.shape[0], len(MOMENT_ARMS)))
        data.qpos[:] = model.qpos0
        data.qpos[self._abduction] = 0.0
        with _quiet(mujoco):  # a warning of MuJoCo's here would land in the user's folder too
            for k, posture in enumerate(theta):
                data.qpos[self._qpos] = posture
                # The stages of mj_fwdPosition that the actuator moments need (no collisions).
                mujoco.mj_kinematics(model, data)
                mujoco.mj_comPos(model, data)
                mujoco.mj_tendon(model, data)
                mujoco.mj_transmission(model, data)
                mujoco.mju_sparse2dense(moment, data.actuator_moment, data.moment_rownnz, data.moment_rowadr,
                                        data.moment_colind)
                out[k] = moment[self._rows, self._cols]
        return out * self._signs


def myohand_geometry(theta) -> tuple[np.ndarray, np.ndarray, str, list[str]]:
    """MyoHand's geometry at the postures ``theta`` (n, 3) rad: relaxfinger's moment arms
    (n, 13) m, the maximal forces (6,) N in MUSCLES order, the source ('MyoHand (myo-sim
    0.2.4, MuJoCo 3.17.0)') and the warnings (one line each) where an arm of MyoHand
    acts against relaxfinger's sign of it (:func:`sign_warnings`).

    Raises :class:`~relaxfinger.io.geometry.GeometryError`: without MuJoCo and myo-sim
    (key ``model.geometry``), for a posture outside MyoHand's joint ranges (key
    ``postures``), or for an arm that is not a finite number or above 0.05 m.
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    hand = MyoHand()
    _check_range(theta, hand.ranges)
    arms = hand.arms(theta)
    for k, name in enumerate(MOMENT_ARMS):
        bad = np.flatnonzero(~np.isfinite(arms[:, k]) | (np.abs(arms[:, k]) > MAX_ARM_M))
        if bad.size:
            i = int(bad[0])
            raise GeometryError(f"posture {i}: MyoHand's {name} ({MYOHAND_MAP[name][0]}) is {arms[i, k]:.6g} m, "
                                f"not a finite number of at most {MAX_ARM_M} m", "model.geometry")
    return arms, hand.fmax, hand.source, sign_warnings(arms)


def _deg(v: float) -> str:
    return f"{v:.1f}".replace("-", "\u2212") + "\u00b0"


def _check_range(theta: np.ndarray, ranges: np.ndarray) -> None:
    """The first posture (then joint) outside MyoHand's range, as a GeometryError."""
    outside = (theta < ranges[:, 0] - RANGE_SLACK_RAD) | (theta > ranges[:, 1] + RANGE_SLACK_RAD)
    bad = np.argwhere(outside)
    if bad.size:
        k, j = (int(x) for x in bad[0])
        lo, hi = (f"{round(float(np.degrees(v)), 1):g}".replace("-", "\u2212") for v in ranges[j])
        raise GeometryError(f"posture {k}: {JOINTS[j]} {_deg(np.degrees(theta[k, j]))} is outside MyoHand's range "
                            f"{lo}\u2026{hi}\u00b0 ({MYOHAND_JOINTS[j]})", "postures")


def sign_warnings(arms: np.ndarray, most_runs: int = 4) -> list[str]:
    """One line per (moment arm, run of postures) where MyoHand's arm has the sign
    opposite to relaxfinger's (a negative value in ``arms`` (n, 13) m): the actuator
    flexes where relaxfinger's band extends, or the other way round. MyoHand's value is
    kept; an arm negative in more than ``most_runs`` runs gets one line, its runs summed up.
    """
    out = []
    n = arms.shape[0]
    for k, name in enumerate(MOMENT_ARMS):
        neg = np.flatnonzero(arms[:, k] < 0)
        if not neg.size:
            continue
        actuator, sign = MYOHAND_MAP[name]
        joint = JOINTS[MOMENT_ARM_JOINT[k]]
        acts = "extends" if sign < 0 else "flexes"
        runs = np.split(neg, np.flatnonzero(np.diff(neg) > 1) + 1)
        if len(runs) > most_runs:
            lines = [(f"{neg.size} of {n} postures ({index_runs(neg.tolist(), most=most_runs)})", neg)]
        else:
            lines = [(f"posture {run[0]}" if run.size == 1 else f"postures {index_runs(run.tolist())}", run)
                     for run in runs]
        for where, run in lines:
            low = f"{np.min(arms[run, k]) * 1e3:.3f}".replace("-", "\u2212")
            out.append(f"{where}: MyoHand's {name} is negative (down to {low} mm): {actuator} {acts} the {joint} "
                       "there, and relaxfinger takes it as MyoHand has it")
    return out
