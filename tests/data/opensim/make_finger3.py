"""Write the files of finger3/ with OpenSim itself (the `opensim` package, 4.6).

A planar three-phalanx finger (MCP, PIP and DIP pin joints, flexion positive about z,
the palm towards +y) with six muscles named as relaxfinger's: FDP and FDS on the palmar
side, EDC over cylinders on the dorsal side of each joint (the extensor hood), LU, RI and
UI palmar at the MCP, RI and UI dorsal at the PIP. OpenSim writes the closing motion
(finger_motion.mot, 11 postures, in degrees; and the same table through its table adapter,
finger_motion_table.sto), the model (finger3.osim), and its Analyze tool runs a
MuscleAnalysis over the motion, whose three MomentArm files are kept.

Run: python tests/data/opensim/make_finger3.py   (needs `pip install opensim`)
"""

import math
import shutil
import sys
import tempfile
from pathlib import Path

import opensim as osim

HERE = Path(__file__).resolve().parent / "finger3"
LENGTHS = (0.045, 0.025, 0.018)  # P1, P2, P3 (m)
N = 11


def build_model() -> osim.Model:
    model = osim.Model()
    model.setName("finger3")
    ground = model.getGround()
    bodies = [osim.Body(name, 0.01, osim.Vec3(length / 2, 0, 0), osim.Inertia(1e-6, 1e-6, 1e-6))
              for name, length in zip(("proximal", "middle", "distal"), LENGTHS, strict=True)]
    for b in bodies:
        model.addBody(b)
    P1, P2, P3 = bodies
    for jname, coord, parent, x, child in (("MCP", "mcp_flexion", ground, 0.0, P1),
                                           ("PIP", "pip_flexion", P1, LENGTHS[0], P2),
                                           ("DIP", "dip_flexion", P2, LENGTHS[1], P3)):
        joint = osim.PinJoint(jname, parent, osim.Vec3(x, 0, 0), osim.Vec3(0), child, osim.Vec3(0), osim.Vec3(0))
        c = joint.updCoordinate()
        c.setName(coord)
        c.setRangeMin(-0.5)
        c.setRangeMax(2.0)
        model.addJoint(joint)

    def hood(name, frame, x, radius):
        # Wraps on its dorsal (-y) half only: the extensor tendon slides over the joint.
        w = osim.WrapCylinder()
        w.setName(name)
        w.set_radius(radius)
        w.set_length(0.03)
        w.set_quadrant("-y")
        w.set_translation(osim.Vec3(x, 0, 0))
        frame.addWrapObject(w)
        return w

    mcp, pip, dip = (hood("mcp_hood", ground, 0.0, 0.007), hood("pip_hood", P1, LENGTHS[0], 0.004),
                     hood("dip_hood", P2, LENGTHS[1], 0.003))

    def muscle(name, points, wraps=()):
        m = osim.Thelen2003Muscle(name, 50.0, 0.07, 0.2, 0.0)
        for k, (frame, x, y) in enumerate(points):
            m.addNewPathPoint(f"{name}-P{k + 1}", frame, osim.Vec3(x, y, 0))
        for w in wraps:
            m.updGeometryPath().addPathWrap(w)
        model.addForce(m)

    muscle("FDP", [(ground, -0.08, 0.011), (ground, -0.012, 0.011), (P1, 0.010, 0.008), (P1, 0.036, 0.007),
                   (P2, 0.007, 0.006), (P2, 0.018, 0.005), (P3, 0.006, 0.004)])
    muscle("FDS", [(ground, -0.08, 0.013), (ground, -0.012, 0.013), (P1, 0.010, 0.010), (P1, 0.036, 0.007),
                   (P2, 0.009, 0.005)])
    muscle("EDC", [(ground, -0.08, -0.009), (ground, -0.015, -0.009), (P1, 0.012, -0.008), (P1, 0.034, -0.006),
                   (P2, 0.007, -0.005), (P2, 0.017, -0.0045), (P3, 0.005, -0.0035)], (mcp, pip, dip))
    muscle("LU", [(ground, -0.03, 0.010), (ground, -0.010, 0.009), (P1, 0.015, 0.004)])
    muscle("RI", [(ground, -0.035, 0.006), (ground, -0.008, 0.007), (P1, 0.014, 0.004), (P1, 0.034, -0.0055),
                  (P2, 0.010, -0.0045)], (pip,))
    muscle("UI", [(ground, -0.035, 0.005), (ground, -0.008, 0.006), (P1, 0.014, 0.0035), (P1, 0.034, -0.005),
                  (P2, 0.010, -0.0042)], (pip,))
    model.finalizeConnections()
    model.initSystem()
    return model


def write_motion(folder: Path) -> Path:
    """The closing motion: 0 to (70, 80, 60) deg at MCP, PIP, DIP, a sin² ramp over 1 s."""
    sto = osim.Storage()
    labels = osim.ArrayStr()
    for s in ("time", "mcp_flexion", "pip_flexion", "dip_flexion"):
        labels.append(s)
    sto.setColumnLabels(labels)
    for i in range(N):
        s = math.sin(math.pi / 2 * i / (N - 1)) ** 2
        v = osim.Vector(3, 0.0)
        for j, peak in enumerate((70.0, 80.0, 60.0)):
            v.set(j, peak * s)
        sto.append(0.1 * i, v)
    sto.setInDegrees(True)
    sto.setName("finger_motion")
    sto.printResult(sto, "finger_motion", str(folder), -1, ".mot")
    return folder / "finger_motion.mot"


def main(out: Path = HERE) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        model = build_model()
        model.printToXML(str(work / "finger3.osim"))
        mot = write_motion(work)
        osim.STOFileAdapter.write(osim.TimeSeriesTable(str(mot)), str(work / "finger_motion_table.sto"))
        tool = osim.AnalyzeTool()
        tool.setName("finger3")
        tool.setModelFilename(str(work / "finger3.osim"))
        tool.setCoordinatesFileName(str(mot))
        tool.setLowpassCutoffFrequency(-1)
        tool.setInitialTime(0.0)
        tool.setFinalTime(0.1 * (N - 1))
        tool.setResultsDir(str(work))
        analysis = osim.MuscleAnalysis()
        analysis.setComputeMoments(True)
        tool.getAnalysisSet().cloneAndAppend(analysis)
        tool.printToXML(str(work / "setup.xml"))
        osim.AnalyzeTool(str(work / "setup.xml")).run()  # as `opensim-cmd run-tool setup.xml` would
        keep = ["finger3.osim", "finger_motion.mot", "finger_motion_table.sto"]
        keep += [f"finger3_MuscleAnalysis_MomentArm_{c}_flexion.sto" for c in ("dip", "pip", "mcp")]
        for name in keep:
            shutil.copyfile(work / name, out / name)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE)
