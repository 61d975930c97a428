"""camera_driver with driver=tapo in its own process, reading a real RTSP stream on 127.0.0.1."""

from __future__ import annotations

import pytest
from rtsp_server import RtpSource, RtspTestServer, ffmpeg_available, free_tcp_port

from harness import NodeProcess
from saccade_ros.ros import msgs, qos

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import Image, JointState

pytestmark = pytest.mark.skipif(
    not ffmpeg_available(),
    reason="ffmpeg is not installed (Debian: apt-get install -y ffmpeg); it generates the stream",
)


def test_tapo_driver_streams_rtsp_frames_and_reports_pan_tilt_health(probe, node_env, tmp_path):
    source = RtpSource(tmp_path)
    server = RtspTestServer(source, free_tcp_port(), "cam", "pw:with@chars")
    server.start()
    node_env["TAPO_RTSP_PASSWORD"] = "pw:with@chars"  # not in the parameters, not in logs
    args = [
        "--ros-args",
        "-p",
        "driver:=tapo",
        "-p",
        "tapo.host:=127.0.0.1",
        "-p",
        f"tapo.rtsp_port:={server.port}",
        "-p",
        "tapo.rtsp_user:=cam",
        "-p",
        "width:=80",
        "-p",
        "height:=60",
        "-p",
        "frame_rate:=15.0",
        "-p",
        "tapo.calibrate_on_start:=false",
    ]
    images = probe.subscribe("image_raw", Image, qos.image_qos(depth=10))
    joints = probe.subscribe("joint_states", JointState, qos.STATE_QOS)
    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    try:
        with NodeProcess("saccade_ros.nodes.camera_driver", args, env=node_env) as node:
            assert probe.spin_until(lambda: len(images) >= 5, 30.0), node.output()

            def ptz_reported() -> bool:
                if not diags:
                    return False
                d = msgs.diagnostics_from_msg(diags[-1])["saccade/camera_driver: camera"]
                return d.get("ptz_error", "") != ""

            assert probe.spin_until(ptz_reported, 15.0), node.output()
            assert node.stop() == 0, node.output()
            out = node.output()
    finally:
        server.close()
        source.close()
    array, encoding = msgs.image_from_msg(images[-1])
    assert array.shape == (60, 80, 3) and encoding == "bgr8"  # resized to width x height
    stamps = [msgs.stamp_to_sec(m.header.stamp) for m in images]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    state = msgs.pan_tilt_from_joint_state(joints[-1])
    assert (state.pan, state.tilt) == (0.0, 0.0)  # dead-reckoned home, no move possible
    d = msgs.diagnostics_from_msg(diags[-1])["saccade/camera_driver: camera"]
    assert d["driver"] == "tapo" and d["stream_state"] == "connected", d
    # nothing answers the pan/tilt API on 127.0.0.1:443 (or pytapo is absent): said clearly
    assert "unreachable" in d["ptz_error"] or "pytapo is not installed" in d["ptz_error"], d
    assert "pw:with@chars" not in out
    # the Tapo defaults of the common parameters, not the simulator's (±160° pan)
    assert "limits pan [-2.793, 2.793]" in out, out
