#!/usr/bin/env python3
"""Replay a Robotiq 2F-85 trial list in PyBullet driving the URDF itself, and report how its
outcomes agree with ours (the `pads` and the `articulated` model).

PyBullet runs the gripper the way PyBullet grasping code does (e.g. the UR5 + Robotiq
examples): the URDF loaded as one multibody, every joint's default motor switched off, each
mimic joint tied to `finger_joint` by a `JOINT_GEAR` constraint (gear ratio −multiplier,
erp 1), `finger_joint` under `POSITION_CONTROL` with a force and speed limit, and the floating
base held by a `JOINT_FIXED` constraint moved every step, as the anchor moves its box
gripper. PyBullet treats each link's STL collision mesh as its convex hull. Scene and
protocol are the anchor's (`shared/anchors/bench_pybullet_grasp.py`, constants imported so
they cannot drift): the plane, the reference tube (the 32-segment mesh) at the pose our
simulator settled it in, Mars gravity, 240 Hz, 50 solver iterations.

The torque and speed limits of `finger_joint` come from the trial list's header: those that
give the pads our drive's 10 N and 0.1 m/s at the open pose (the URDF's own `effort` is
1000 N·m, which the anchor's 10 N pads would not match).

Input: the JSON written by
`cargo run --release -p grasp-trials --example agreement_export_robotiq -- OUT.json S T`.
Usage: replay_pybullet_robotiq.py TRIALS.json [--anchors DIR] [--settle-steps 48] [--out R.json]
"""
import argparse
import json
import os
import sys
import time

import pybullet as p


def quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("trials")
    ap.add_argument("--anchors", default=os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                                       "../../../../shared/anchors"))
    ap.add_argument("--settle-steps", type=int, default=48)
    ap.add_argument("--gear-max-force", type=float, default=100.0)
    ap.add_argument("--out", default=None)
    ap.add_argument("--verbose", action="store_true")
    a = ap.parse_args()
    sys.path.insert(0, os.path.abspath(a.anchors))
    import bench_pybullet_grasp as B  # noqa: E402  (the anchor: constants and tube writer)
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from replay_pybullet import reset_scene, tube_mesh  # noqa: E402  (the same scene)

    tube_obj = tube_mesh(B)

    data = json.load(open(a.trials))
    hdr = {k: v for k, v in data.items() if k != "scenes"}
    c = p.connect(p.DIRECT)
    rows = []
    t_trials = 0.0
    for sc in data["scenes"]:
        tube = reset_scene(c, B, tube_obj, sc)
        park = list(B.GRIPPER_PARK)
        grip = p.loadURDF(hdr["urdf"], park, [0, 0, 0, 1], physicsClientId=c)
        joints = {}
        mimic = {}
        for j in range(p.getNumJoints(grip, physicsClientId=c)):
            info = p.getJointInfo(grip, j, physicsClientId=c)
            joints[info[1].decode()] = j
            p.changeDynamics(grip, j, lateralFriction=hdr["friction"], physicsClientId=c)
            # PyBullet's default velocity motors hold every joint; switch them off.
            p.setJointMotorControl2(grip, j, p.VELOCITY_CONTROL, targetVelocity=0, force=0,
                                    physicsClientId=c)
        p.changeDynamics(grip, -1, lateralFriction=hdr["friction"], physicsClientId=c)
        # The URDF's mimic rules (pybullet does not read <mimic>): parse them from the file.
        import xml.etree.ElementTree as ET
        for je in ET.parse(hdr["urdf"]).getroot().iter("joint"):
            m = je.find("mimic")
            if m is not None:
                mimic[je.get("name")] = (m.get("joint"), float(m.get("multiplier", 1.0)),
                                         float(m.get("offset", 0.0)))
        act = joints[hdr["actuated_joint"]]
        for name, (parent, mult, _off) in mimic.items():
            cid = p.createConstraint(grip, joints[parent], grip, joints[name], jointType=p.JOINT_GEAR,
                                     jointAxis=[0, 1, 0], parentFramePosition=[0, 0, 0],
                                     childFramePosition=[0, 0, 0], physicsClientId=c)
            p.changeConstraint(cid, gearRatio=-mult, maxForce=a.gear_max_force, erp=1, physicsClientId=c)
            # This URDF's limits contradict its own mimic rules (lower 0 on joints that mimic
            # with −1); PyBullet enforces them and the linkage locks, so lift them (our model
            # applies limits to the actuated joint only).
            p.changeDynamics(grip, joints[name], jointLowerLimit=-3.2, jointUpperLimit=3.2, physicsClientId=c)
        con = p.createConstraint(grip, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], park,
                                 physicsClientId=c)
        p.changeConstraint(con, park, [0, 0, 0, 1], maxForce=B.GRIP_CONSTRAINT_MAX_FORCE, physicsClientId=c)
        for _ in range(a.settle_steps):
            p.stepSimulation(physicsClientId=c)
        z0 = p.getBasePositionAndOrientation(tube, physicsClientId=c)[0][2]
        state = p.saveState(physicsClientId=c)
        pads = [joints[n] for n in joints if "inner_finger" in n and "joint" in n]
        com_local = p.getDynamicsInfo(grip, -1, physicsClientId=c)[3]
        bip = hdr["base_in_palm_m"]
        bq = hdr["base_in_palm_quat_xyzw"]
        t0 = time.perf_counter()
        for t in sc["trials"]:
            gx, gy, yaw, theta = t["x"], t["y"], t["yaw"], t["theta"]
            # Palm to fingertips at this opening (the pads sit lower the less the 2F-85 opens).
            tip = t.get("tip_offset_m", hdr["tip_offset_m"])
            qy = p.getQuaternionFromEuler([0, 0, yaw])
            orn = quat_mul(qy, bq)
            off = p.rotateVector(qy, bip)

            # PyBullet places and constrains a multibody's base by its inertial frame (the
            # centre of mass), not by the link frame: move the link frame where ours is.
            com = p.rotateVector(orn, com_local)

            def base_at(zb):
                return [gx + off[0] + com[0], gy + off[1] + com[1], zb + off[2] + com[2]]

            p.restoreState(state, physicsClientId=c)
            zb = B.APPROACH_TIP_Z + tip
            p.resetBasePositionAndOrientation(grip, base_at(zb), orn, physicsClientId=c)
            p.resetBaseVelocity(grip, [0, 0, 0], [0, 0, 0], physicsClientId=c)
            p.resetJointState(grip, act, theta, 0.0, physicsClientId=c)
            for name, (_parent, mult, offs) in mimic.items():
                p.resetJointState(grip, joints[name], mult * theta + offs, 0.0, physicsClientId=c)

            def drive(target):
                p.setJointMotorControl2(grip, act, p.POSITION_CONTROL, targetPosition=target,
                                        force=hdr["finger_torque_nm"],
                                        maxVelocity=hdr["finger_max_speed_radps"], physicsClientId=c)

            drive(theta)
            p.changeConstraint(con, base_at(zb), orn, maxForce=B.GRIP_CONSTRAINT_MAX_FORCE, physicsClientId=c)
            for _ in range(B.PRE_STEPS):
                p.stepSimulation(physicsClientId=c)
            dz = B.DESCEND_SPEED * B.TIMESTEP
            for _ in range(B.DESCEND_MAX_STEPS):
                zb -= dz
                p.changeConstraint(con, base_at(zb), orn, maxForce=B.GRIP_CONSTRAINT_MAX_FORCE,
                                   physicsClientId=c)
                p.stepSimulation(physicsClientId=c)
                if p.getContactPoints(bodyA=grip, physicsClientId=c):
                    break
                # `reach_m`: how far the closing fingertips still swing down (the trial list's
                # z_limit_tips: closing); 0 holds the limit for the open tips, the reference's.
                if zb - tip - t.get("reach_m", 0.0) <= B.Z_LIMIT_TIP:
                    break
            drive(hdr["theta_closed"])
            if a.verbose:
                print("descent ended: tip height", zb - tip, "contacts",
                      [(q[2], q[3], q[4], round(q[8], 4)) for q in p.getContactPoints(bodyA=grip, physicsClientId=c)],
                      file=sys.stderr)
            for k in range(B.CLOSE_STEPS):
                p.stepSimulation(physicsClientId=c)
                if a.verbose and k % 20 == 0:
                    print("close", k, "finger", round(p.getJointState(grip, act, physicsClientId=c)[0], 4),
                          "joints", [round(p.getJointState(grip, j, physicsClientId=c)[0], 3) for j in range(8)],
                          "contacts", sorted({(q[2], q[3]) for q in p.getContactPoints(bodyA=grip, physicsClientId=c)}),
                          file=sys.stderr)
            for _ in range(B.LIFT_STEPS):
                zb += B.LIFT_SPEED * B.TIMESTEP
                p.changeConstraint(con, base_at(zb), orn, maxForce=B.GRIP_CONSTRAINT_MAX_FORCE,
                                   physicsClientId=c)
                p.stepSimulation(physicsClientId=c)
            for _ in range(B.HOLD_STEPS):
                p.stepSimulation(physicsClientId=c)
            tz = p.getBasePositionAndOrientation(tube, physicsClientId=c)[0][2]
            if a.verbose:
                print("trial", t, "tube rise", tz - z0, "finger", p.getJointState(grip, act, physicsClientId=c)[0],
                      "base", p.getBasePositionAndOrientation(grip, physicsClientId=c)[0], file=sys.stderr)
            touch = [bool(p.getContactPoints(bodyA=grip, bodyB=tube, linkIndexA=k, physicsClientId=c))
                     for k in pads]
            ok = (tz - z0 >= B.SUCCESS_MIN_LIFT) and all(touch)
            row = dict(scene=sc["scene"], pybullet=ok, pybullet_lift=tz - z0)
            # Every model the trial list carries an outcome of (`<model>_success`).
            row.update({k[:-len("_success")]: bool(v) for k, v in t.items() if k.endswith("_success")})
            rows.append(row)
        t_trials += time.perf_counter() - t0
    p.disconnect(c)
    n = max(1, len(rows))

    def agree(k1, k2):
        return sum(1 for r in rows if r[k1] == r[k2]) / n

    models = [k for k in (rows[0] if rows else {}) if k not in ("scene", "pybullet", "pybullet_lift")]
    res = dict(trials=len(rows), pybullet_success=sum(r["pybullet"] for r in rows) / n)
    for m in models:
        res[f"{m}_success"] = sum(r[m] for r in rows) / n
        res[f"{m}_vs_pybullet"] = agree(m, "pybullet")
        # PyBullet's successes this model also finds.
        res[f"{m}_finds_pybullet_successes"] = sum(1 for r in rows if r[m] and r["pybullet"])
    if "pads" in models and "articulated" in models:
        res["pads_vs_articulated"] = agree("pads", "articulated")
    res["pybullet_trials_per_s"] = len(rows) / max(t_trials, 1e-9)
    print(json.dumps(res))
    if a.out:
        json.dump(dict(summary=res, rows=rows), open(a.out, "w"), indent=1)


if __name__ == "__main__":
    main()
