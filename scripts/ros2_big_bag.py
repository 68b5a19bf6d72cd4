"""A ≥ 1 GB synthetic rosbag2 recording for `zlik data import-ros2`'s throughput figure
: odometry at 50 Hz and Twist commands at 20 Hz are ~5 % of the bytes, an
unrelated camera topic (66 kB images at 10 Hz) the rest, interleaved in time as a
robot would record them. Written by `rosbags` (see scripts/ros2_fixtures.py).

    .venv-ros/bin/python scripts/ros2_big_bag.py OUT_DIR [SECONDS] [--no-camera]

`--no-camera` leaves the camera out: then every byte is odometry or commands, the case
where the importer's memory would grow with the bag if it kept the samples.
"""
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import ros2_fixtures as fx  # noqa: E402


def main():
    out = Path(sys.argv[1])
    seconds = float(sys.argv[2]) if len(sys.argv) > 2 else 1430.0
    camera = "--no-camera" not in sys.argv[3:]
    w = fx.Writer(out, version=9, storage_plugin=fx.StoragePlugin.MCAP)
    w.open()
    odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=fx.ts)
    cmd = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=fx.ts)
    cam = w.add_connection("/camera/image_raw", "sensor_msgs/msg/Image", typestore=fx.ts)
    pixels = np.random.default_rng(0).integers(0, 255, 66_000, dtype=np.uint8)
    start = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    for i in range(int(seconds * 100)):  # a 10 ms clock
        ns = fx.EPOCH + i * 10_000_000
        t = i * 0.01
        v, om = 2.0 + math.sin(0.1 * t), 0.3 * math.sin(0.05 * t)
        if i % 2 == 0:
            msg = fx.odometry(ns, fx.arc(t, start, 2.0, 0.1), v, om)
            w.write(odom, ns, fx.ts.serialize_cdr(msg, "nav_msgs/msg/Odometry"))
        if i % 5 == 0:
            w.write(cmd, ns, fx.ts.serialize_cdr(fx.twist(v, om), "geometry_msgs/msg/Twist"))
        if camera and i % 10 == 0:
            img = fx.T["sensor_msgs/msg/Image"](header=fx.header(ns, "camera"), height=100, width=220,
                                                encoding="rgb8", is_bigendian=0, step=660, data=pixels)
            w.write(cam, ns, fx.ts.serialize_cdr(img, "sensor_msgs/msg/Image"))
    w.close()


if __name__ == "__main__":
    main()
