"""Writes the ROS 2 bag fixtures of kernels_tests/fixtures/ros2 with `rosbags`, an
independent rosbag2 writer (pure Python: real CDR, real rosbag2 metadata, MCAP storage).

    python3 -m venv .venv-ros && .venv-ros/bin/pip install rosbags mcap
    .venv-ros/bin/python scripts/ros2_fixtures.py [SHARD]

SHARD: one of our generated shards (default: the first of datasets/quick/test_fwd_test);
its first trial, read with the official `mcap` reader, becomes the round-trip bags.
Re-run only to change the fixtures; the tests read the committed files.
"""
import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

OUT = Path(__file__).resolve().parent.parent / "kernels_tests" / "fixtures" / "ros2"
EPOCH = 1_750_000_000 * 10**9  # 2025-06-15, a real epoch
ts = get_typestore(Stores.ROS2_HUMBLE)
ts.register(get_types_from_msg(
    "float32 steering_angle\nfloat32 steering_angle_velocity\nfloat32 speed\nfloat32 acceleration\nfloat32 jerk",
    "ackermann_msgs/msg/AckermannDrive"))
ts.register(get_types_from_msg("std_msgs/Header header\nackermann_msgs/AckermannDrive drive",
                               "ackermann_msgs/msg/AckermannDriveStamped"))
T = ts.types


def stamp(ns):
    return T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def header(ns, frame):
    return T["std_msgs/msg/Header"](stamp=stamp(ns), frame_id=frame)


def quat(roll, pitch, yaw):
    """ZYX Euler → quaternion (x, y, z, w)."""
    cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return T["geometry_msgs/msg/Quaternion"](
        x=sr * cp * cy - cr * sp * sy, y=cr * sp * cy + sr * cp * sy,
        z=cr * cp * sy - sr * sp * cy, w=cr * cp * cy + sr * sp * sy)


def vec(x, y, z):
    return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def point(x, y, z):
    return T["geometry_msgs/msg/Point"](x=x, y=y, z=z)


def pose(p):
    return T["geometry_msgs/msg/Pose"](position=point(*p[:3]), orientation=quat(*p[3:]))


def twist(v, w):
    return T["geometry_msgs/msg/Twist"](linear=vec(v, 0.0, 0.0), angular=vec(0.0, 0.0, w))


def odometry(ns, p, v, w):
    cov = np.zeros(36)
    return T["nav_msgs/msg/Odometry"](
        header=header(ns, "odom"), child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose(p), covariance=cov),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist(v, w), covariance=cov))


class Bag:
    """A rosbag2 folder (or, with `single`, just its .mcap) written by rosbags."""

    def __init__(self, name, single=False):
        self.dir = OUT / name
        shutil.rmtree(self.dir, ignore_errors=True)
        self.single, self.name = single, name
        self.w = Writer(self.dir, version=9, storage_plugin=StoragePlugin.MCAP)
        self.w.open()
        self.conns = {}

    def put(self, topic, msgtype, ns, msg, log_delay_ns=1_000_000):
        if topic not in self.conns:
            self.conns[topic] = self.w.add_connection(topic, msgtype, typestore=ts)
        self.w.write(self.conns[topic], ns + log_delay_ns, ts.serialize_cdr(msg, msgtype))

    def close(self):
        self.w.close()
        if self.single:
            mcap = next(self.dir.glob("*.mcap"))
            shutil.move(mcap, OUT / f"{self.name}.mcap")
            shutil.rmtree(self.dir)


def arc(t, start, v, w):
    """Pose after t s of constant v, ω from `start` (x, y, z, roll, pitch, yaw)."""
    x, y, z, roll, pitch, yaw = start
    if abs(w) < 1e-12:
        return [x + v * t * math.cos(yaw), y + v * t * math.sin(yaw), z, roll, pitch, yaw]
    r = v / w
    return [x + r * (math.sin(yaw + w * t) - math.sin(yaw)), y - r * (math.cos(yaw + w * t) - math.cos(yaw)),
            z, roll, pitch, yaw + w * t]


def straight():
    """Odometry at 50 Hz and Twist commands at 10 Hz: 2 m/s at a 30° heading for 4 s."""
    b = Bag("straight")
    start = [10.0, -5.0, 0.2, 0.0, 0.0, math.radians(30)]
    for i in range(201):
        b.put("/odom", "nav_msgs/msg/Odometry", EPOCH + i * 20_000_000, odometry(EPOCH + i * 20_000_000,
              arc(i * 0.02, start, 2.0, 0.0), 2.0, 0.0))
    for i in range(40):
        b.put("/cmd_vel", "geometry_msgs/msg/Twist", EPOCH + i * 100_000_000, twist(2.0, 0.0), log_delay_ns=0)
    b.close()


def arc50():
    """Odometry at 50 Hz, 7 ms off our grid (no sample lands on it), on a 4 m circle
    at 3 m/s: what the interpolation bound is about."""
    b = Bag("arc50")
    start = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    for i in range(201):
        ns = EPOCH + 7_000_000 + i * 20_000_000
        b.put("/odom", "nav_msgs/msg/Odometry", ns, odometry(ns, arc(ns_s(ns), start, 3.0, 0.75), 3.0, 0.75))
    for i in range(41):
        b.put("/cmd_vel", "geometry_msgs/msg/Twist", EPOCH + i * 100_000_000, twist(3.0, 0.75), log_delay_ns=0)
    b.close()


def turn():
    """Motion capture (PoseStamped, 100 Hz) on a 5 m circle at 2.5 m/s, with a constant
    0.05 rad roll, and TwistStamped commands at 20 Hz."""
    b = Bag("turn")
    start = [0.0, 0.0, 0.0, 0.05, 0.0, 0.0]
    for i in range(401):
        ns = EPOCH + i * 10_000_000
        msg = T["geometry_msgs/msg/PoseStamped"](header=header(ns, "map"), pose=pose(arc(i * 0.01, start, 2.5, 0.5)))
        b.put("/mocap/pose", "geometry_msgs/msg/PoseStamped", ns, msg)
    for i in range(80):
        ns = EPOCH + i * 50_000_000
        msg = T["geometry_msgs/msg/TwistStamped"](header=header(ns, "base_link"), twist=twist(2.5, 0.5))
        b.put("/cmd", "geometry_msgs/msg/TwistStamped", ns, msg)
    b.close()


def gap():
    """Odometry at 20 Hz, 3 s, a 1.2 s dropout, 3 s more: two trials."""
    b = Bag("gap")
    start = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    for i in list(range(61)) + list(range(85, 146)):
        ns = EPOCH + i * 50_000_000
        b.put("/odom", "nav_msgs/msg/Odometry", ns, odometry(ns, arc(i * 0.05, start, 1.5, 0.2), 1.5, 0.2))
    for i in range(146):
        b.put("/cmd_vel", "geometry_msgs/msg/Twist", EPOCH + i * 50_000_000, twist(1.5, 0.2), log_delay_ns=0)
    b.close()


def extra():
    """/tf (odom → base_link and base_link → laser, 30 Hz), Ackermann commands, and an
    unrelated camera topic that is most of the bag's bytes."""
    b = Bag("extra")
    rng = np.random.default_rng(0)
    start = [1.0, 2.0, 0.0, 0.0, 0.0, -0.3]
    wheelbase = 0.30  # configs/vehicles/scale_10th.toml
    v, steer = 1.2, 0.2
    w = v * math.tan(steer) / wheelbase
    for i in range(121):
        ns = EPOCH + i * 33_333_333
        p = arc(ns_s(ns), start, v, w)
        tf = T["geometry_msgs/msg/TransformStamped"](
            header=header(ns, "odom"), child_frame_id="base_link",
            transform=T["geometry_msgs/msg/Transform"](translation=vec(*p[:3]), rotation=quat(*p[3:])))
        laser = T["geometry_msgs/msg/TransformStamped"](
            header=header(ns, "base_link"), child_frame_id="laser",
            transform=T["geometry_msgs/msg/Transform"](translation=vec(0.1, 0.0, 0.2), rotation=quat(0, 0, 0)))
        b.put("/tf", "tf2_msgs/msg/TFMessage", ns, T["tf2_msgs/msg/TFMessage"](transforms=[laser, tf]))
    for i in range(80):
        ns = EPOCH + i * 50_000_000
        drive = T["ackermann_msgs/msg/AckermannDrive"](steering_angle=steer, steering_angle_velocity=0.0,
                                                       speed=v, acceleration=0.0, jerk=0.0)
        msg = T["ackermann_msgs/msg/AckermannDriveStamped"](header=header(ns, "base_link"), drive=drive)
        b.put("/drive", "ackermann_msgs/msg/AckermannDriveStamped", ns, msg)
    for i in range(40):
        ns = EPOCH + i * 100_000_000
        img = T["sensor_msgs/msg/Image"](header=header(ns, "camera"), height=16, width=32, encoding="rgb8",
                                         is_bigendian=0, step=96, data=rng.integers(0, 255, 1536, dtype=np.uint8))
        b.put("/camera/image_raw", "sensor_msgs/msg/Image", ns, img)
    b.close()


def faulty():
    """Two faulty recordings: 5 odometry messages with a NaN quaternion (skipped and
    counted), and stamps that go backwards once (an error naming the message)."""
    for name in ("nan_quat", "backwards"):
        b = Bag(name)
        start = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        for i in range(61):
            ns = EPOCH + i * 50_000_000
            if name == "backwards" and i == 40:
                ns -= 120_000_000
            msg = odometry(ns, arc(i * 0.05, start, 1.0, 0.0), 1.0, 0.0)
            if name == "nan_quat" and 30 <= i < 35:
                msg.pose.pose.orientation.w = float("nan")
            b.put("/odom", "nav_msgs/msg/Odometry", EPOCH + i * 50_000_000, msg)
            b.put("/cmd_vel", "geometry_msgs/msg/Twist", EPOCH + i * 50_000_000, twist(1.0, 0.0), log_delay_ns=0)
        b.close()


def ns_s(ns):
    return (ns - EPOCH) * 1e-9


def roundtrip(shard):
    """The first 6 s of our first trial of `shard` as Odometry + TwistStamped at its own 20 Hz grid, and
    the trial itself (steps as our writer wrote them) for the test to compare with."""
    from mcap.reader import make_reader
    steps, trial = [], None
    with open(shard, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            msg = json.loads(message.data)
            if channel.topic == "/zlik/trial" and trial is None:
                trial = msg
            elif channel.topic == "/zlik/step" and trial and msg["trial_id"] == trial["trial_id"]:
                steps.append(msg)
    steps = steps[:120]  # 6 s: small enough to commit
    b = Bag("roundtrip_20hz", single=True)
    for s in steps:
        ns = EPOCH + s["step"] * 50_000_000
        b.put("/odom", "nav_msgs/msg/Odometry", ns, odometry(ns, s["pose"], s["cmd"][0], s["cmd"][1]))
        msg = T["geometry_msgs/msg/TwistStamped"](header=header(ns, "base_link"), twist=twist(*s["cmd"]))
        b.put("/cmd_vel", "geometry_msgs/msg/TwistStamped", ns, msg)
    b.close()
    keep = {"trial_id": trial["trial_id"], "vehicle": trial["vehicle"]["id"],
            "steps": [{"pose": s["pose"], "cmd": s["cmd"]} for s in steps]}
    (OUT / "roundtrip_trial.json").write_text(json.dumps(keep))


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    root = Path(__file__).resolve().parent.parent
    shard = Path(sys.argv[1]) if len(sys.argv) > 1 else sorted((root / "datasets/quick/test_fwd_test").glob("*.mcap"))[0]
    straight()
    arc50()
    turn()
    gap()
    extra()
    faulty()
    roundtrip(shard)
    for p in sorted(OUT.rglob("*")):
        if p.is_file():
            print(f"{p.relative_to(OUT)}: {p.stat().st_size} bytes")
