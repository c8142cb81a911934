#!/usr/bin/env python3
"""Replay a trial list in PyBullet with the anchor benchmark's setup, and report agreement.

A copy of `shared/anchors/bench_pybullet_grasp.py`'s `Sim` (same protocol constants, imported
from that script so they cannot drift), extended to replay given trials instead of sampling:
the scene is the plane and the reference tube (the 32-segment mesh) placed at the pose our
simulator settled it in (then `--settle-steps` PyBullet steps so its contacts form), and each
trial is (x, y, yaw, w) in world terms: the gripper is teleported above (x, y) with yaw `yaw`
about +z (closing axis = gripper local x, as in ours) and opened to w; the attempt's phases
are the anchor's `attempt()` verbatim from the restore on.

Input: the JSON written by `cargo run --release -p grasp-trials --example agreement_export`.
Usage: replay_pybullet.py TRIALS.json [--anchors DIR] [--settle-steps 48] [--out RESULT.json]
"""
import argparse
import json
import os
import sys
import tempfile

import pybullet as p


def reset_scene(c, B, tube_obj, sc):
    """The anchor's world (timestep, solver, gravity, the plane) with the reference tube at the
    pose our simulator settled it in (`sc["tube_pos"]`, `sc["tube_quat_xyzw"]`); returns the
    tube's body id. `B` is the anchor module, `c` the physics client."""
    p.resetSimulation(physicsClientId=c)
    p.setTimeStep(B.TIMESTEP, physicsClientId=c)
    p.setPhysicsEngineParameter(numSolverIterations=B.NUM_SOLVER_ITERATIONS,
                                numSubSteps=B.NUM_SUB_STEPS, physicsClientId=c)
    p.setGravity(*B.GRAVITY, physicsClientId=c)
    pc = p.createCollisionShape(p.GEOM_PLANE, planeNormal=[0, 0, 1], physicsClientId=c)
    plane = p.createMultiBody(0, pc, -1, [0, 0, 0], physicsClientId=c)
    p.changeDynamics(plane, -1, lateralFriction=B.PLANE_LATERAL_FRICTION, physicsClientId=c)
    tc = p.createCollisionShape(p.GEOM_MESH, fileName=tube_obj, physicsClientId=c)
    tube = p.createMultiBody(B.TUBE_MASS, tc, -1, sc["tube_pos"], sc["tube_quat_xyzw"], physicsClientId=c)
    p.changeDynamics(tube, -1, lateralFriction=B.TUBE_LATERAL_FRICTION,
                     rollingFriction=B.TUBE_ROLLING_FRICTION, spinningFriction=B.TUBE_SPINNING_FRICTION,
                     restitution=B.TUBE_RESTITUTION, physicsClientId=c)
    return tube


def tube_mesh(B):
    """The anchor's 32-segment tube mesh, written to a temporary folder if the anchor has none."""
    tube_obj = B.TUBE_OBJ if os.path.exists(B.TUBE_OBJ) else os.path.join(tempfile.mkdtemp(), "tube_32.obj")
    if not os.path.exists(tube_obj):
        B.write_tube_obj(tube_obj)
    return tube_obj


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("trials")
    ap.add_argument("--anchors", default=os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                                       "../../../../shared/anchors"))
    ap.add_argument("--settle-steps", type=int, default=48)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    sys.path.insert(0, os.path.abspath(a.anchors))
    import bench_pybullet_grasp as B  # noqa: E402  (the anchor: constants and tube writer)

    tube_obj = tube_mesh(B)

    scenes = json.load(open(a.trials))
    c = p.connect(p.DIRECT)
    agree = total = ours_ok = theirs_ok = 0
    rows = []
    for sc in scenes:
        tube = reset_scene(c, B, tube_obj, sc)
        grip = p.loadURDF(os.path.join(os.path.abspath(a.anchors), "gripper.urdf"), B.GRIPPER_PARK,
                          [0, 0, 0, 1], physicsClientId=c)
        for j in (0, 1):
            p.changeDynamics(grip, j, lateralFriction=B.FINGER_LATERAL_FRICTION, physicsClientId=c)
            p.setJointMotorControl2(grip, j, p.POSITION_CONTROL, targetPosition=0.0,
                                    force=B.FINGER_FORCE, maxVelocity=B.FINGER_MAX_VEL, physicsClientId=c)
        con = p.createConstraint(grip, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], B.GRIPPER_PARK,
                                 physicsClientId=c)
        p.changeConstraint(con, B.GRIPPER_PARK, [0, 0, 0, 1], maxForce=B.GRIP_CONSTRAINT_MAX_FORCE,
                           physicsClientId=c)
        for _ in range(a.settle_steps):
            p.stepSimulation(physicsClientId=c)
        z0 = p.getBasePositionAndOrientation(tube, physicsClientId=c)[0][2]
        state = p.saveState(physicsClientId=c)
        for t in sc["trials"]:
            gx, gy, yaw, w = t["x"], t["y"], t["yaw"], t["w"]
            orn = p.getQuaternionFromEuler([0, 0, yaw])
            p.restoreState(state, physicsClientId=c)
            zb = B.APPROACH_TIP_Z + B.FINGER_TIP_OFFSET
            p.resetBasePositionAndOrientation(grip, [gx, gy, zb], orn, physicsClientId=c)
            p.resetBaseVelocity(grip, [0, 0, 0], [0, 0, 0], physicsClientId=c)
            for j in (0, 1):
                p.resetJointState(grip, j, w / 2, 0.0, physicsClientId=c)
                p.setJointMotorControl2(grip, j, p.POSITION_CONTROL, targetPosition=w / 2,
                                        force=B.FINGER_FORCE, maxVelocity=B.FINGER_MAX_VEL, physicsClientId=c)
            p.changeConstraint(con, [gx, gy, zb], orn, maxForce=B.GRIP_CONSTRAINT_MAX_FORCE, physicsClientId=c)
            for _ in range(B.PRE_STEPS):
                p.stepSimulation(physicsClientId=c)
            dz = B.DESCEND_SPEED * B.TIMESTEP
            for _ in range(B.DESCEND_MAX_STEPS):
                zb -= dz
                p.changeConstraint(con, [gx, gy, zb], orn, maxForce=B.GRIP_CONSTRAINT_MAX_FORCE,
                                   physicsClientId=c)
                p.stepSimulation(physicsClientId=c)
                if p.getContactPoints(bodyA=grip, physicsClientId=c):
                    break
                if zb - B.FINGER_TIP_OFFSET <= B.Z_LIMIT_TIP:
                    break
            for j in (0, 1):
                p.setJointMotorControl2(grip, j, p.POSITION_CONTROL, targetPosition=0.0,
                                        force=B.FINGER_FORCE, maxVelocity=B.FINGER_MAX_VEL, physicsClientId=c)
            for _ in range(B.CLOSE_STEPS):
                p.stepSimulation(physicsClientId=c)
            for _ in range(B.LIFT_STEPS):
                zb += B.LIFT_SPEED * B.TIMESTEP
                p.changeConstraint(con, [gx, gy, zb], orn, maxForce=B.GRIP_CONSTRAINT_MAX_FORCE,
                                   physicsClientId=c)
                p.stepSimulation(physicsClientId=c)
            for _ in range(B.HOLD_STEPS):
                p.stepSimulation(physicsClientId=c)
            tz = p.getBasePositionAndOrientation(tube, physicsClientId=c)[0][2]
            cl = p.getContactPoints(bodyA=grip, bodyB=tube, linkIndexA=0, physicsClientId=c)
            cr = p.getContactPoints(bodyA=grip, bodyB=tube, linkIndexA=1, physicsClientId=c)
            ok = (tz - z0 >= B.SUCCESS_MIN_LIFT) and bool(cl) and bool(cr)
            ours = bool(t["ours_success"])
            total += 1
            agree += int(ok == ours)
            ours_ok += int(ours)
            theirs_ok += int(ok)
            rows.append(dict(scene=sc["scene"], ours=ours, pybullet=ok, ours_lift=t["ours_lift"],
                             pybullet_lift=tz - z0))
    p.disconnect(c)
    both = sum(1 for r in rows if r["ours"] and r["pybullet"])
    res = dict(trials=total, agreement=agree / max(1, total), ours_success=ours_ok / max(1, total),
               pybullet_success=theirs_ok / max(1, total), both_success=both,
               ours_only=sum(1 for r in rows if r["ours"] and not r["pybullet"]),
               pybullet_only=sum(1 for r in rows if r["pybullet"] and not r["ours"]))
    print(json.dumps(res))
    if a.out:
        json.dump(dict(summary=res, rows=rows), open(a.out, "w"), indent=1)


if __name__ == "__main__":
    main()
