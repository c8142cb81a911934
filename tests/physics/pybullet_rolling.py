"""Stopping distance of a rolling tube in PyBullet: the fixture behind grasp-sim's test
`rolling_friction_of_every_pair_stops_a_tube_where_pybullet_does` (pipeline/sim/tests/world.rs).

The reference tube (the 32-sided hull of `anchors/tube_32.obj`: r 0.01 m, 0.12 m, 0.05 kg, the
inertia of a solid cylinder) lies across a slope of `slope_deg` (gravity tilted, Mars 3.71 m/s²,
on a flat plane: the same thing), is given 0.1 m/s down the slope rolling without slipping, and
rolls until it stops (angular speed under 0.05 rad/s for 24 steps) or 10 s pass. Friction 0.8 on
both, restitution 0, 1/240 s steps, 50 solver iterations, as the reference protocol has them.
Each case sets the tube's and the ground's `rollingFriction`.

    python3 -m pip install pybullet numpy
    python3 tests/physics/pybullet_rolling.py --tube ../shared/anchors/tube_32.obj

Prints one JSON line per case: rolling friction of tube and ground, slope, distance rolled
(m) and time to stop (s, or null when it still rolls after 10 s).
"""
import argparse
import json
import math

import pybullet as p

CASES = [
    (0.0, 0.0, 0.0),
    # (tube rollingFriction, ground rollingFriction, slope degrees)
    (0.0005, 0.0, 0.0),
    (0.0, 0.002, 0.0),
    (0.0005, 0.002, 0.0),
    (0.0, 0.002, 4.0),
    (0.0005, 0.002, 6.0),
]


def run(tube_obj, r_tube, r_ground, slope_deg):
    cid = p.connect(p.DIRECT)
    a = math.radians(slope_deg)
    g = 3.71
    p.setGravity(g * math.sin(a), 0.0, -g * math.cos(a))
    p.setTimeStep(1.0 / 240.0)
    p.setPhysicsEngineParameter(numSolverIterations=50)
    plane = p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE))
    p.changeDynamics(plane, -1, lateralFriction=0.8, restitution=0.0, rollingFriction=r_ground,
                     spinningFriction=0.0)
    col = p.createCollisionShape(p.GEOM_MESH, fileName=tube_obj)
    # The mesh's axis is z; lying along y it rolls along x.
    q = p.getQuaternionFromEuler([math.pi / 2, 0, 0])
    tube = p.createMultiBody(0.05, col, basePosition=[0, 0, 0.01], baseOrientation=q)
    m, r, length = 0.05, 0.01, 0.12
    ia = 0.5 * m * r * r
    ip = m * (3 * r * r + length * length) / 12
    p.changeDynamics(tube, -1, lateralFriction=0.8, restitution=0.0, rollingFriction=r_tube,
                     spinningFriction=0.0, localInertiaDiagonal=[ip, ip, ia],
                     linearDamping=0.04, angularDamping=0.04)
    for _ in range(24):
        p.stepSimulation()
    x0 = p.getBasePositionAndOrientation(tube)[0][0]
    v0 = 0.1
    p.resetBaseVelocity(tube, [v0, 0, 0], [0, v0 / r, 0])
    calm, stopped = 0, None
    for n in range(1, 2401):
        p.stepSimulation()
        w = p.getBaseVelocity(tube)[1]
        calm = calm + 1 if math.sqrt(sum(c * c for c in w)) < 0.05 else 0
        if calm >= 24:
            stopped = (n - 24) / 240.0
            break
    x = p.getBasePositionAndOrientation(tube)[0][0]
    p.disconnect(cid)
    return {"tube_rolling_m": r_tube, "ground_rolling_m": r_ground, "slope_deg": slope_deg,
            "distance_m": round(x - x0, 4), "stop_s": stopped}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tube", required=True)
    args = ap.parse_args()
    for case in CASES:
        print(json.dumps(run(args.tube, *case)))


if __name__ == "__main__":
    main()
