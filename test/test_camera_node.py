"""Live input: camera_node reads video files (standing in for V4L2 devices) and an HTTP MJPEG stream.

Pure parts first (source kinds, resolution fit, back-off, a file paced to its rate with capture stamps,
reconnection and a resolution change in the capture loop), then camera_node as its own process over
real DDS: a file that ends and is reopened, a resolution change (scaled camera_info, then refused), and
an HTTP stream that stalls and comes back.
"""

import json
import os
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np
import pytest

from mvpose_ros.core.calibration import save_rig
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.camera_stream import Backoff, CameraStream, CaptureLoop, fit_camera, source_kind
from mvpose_ros.io.synthetic import resolve_rig

FPS = 20.0


def write_video(path, frames, size, fps=FPS):
    """An MJPG .avi of ``frames`` frames (w, h) = ``size``; frame k is grey level 10 k (to tell frames apart)."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    assert writer.isOpened()
    for k in range(frames):
        writer.write(np.full((size[1], size[0], 3), (10 * k) % 250, np.uint8))
    writer.release()
    return path


@pytest.fixture(scope="module")
def rig_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rig")
    rig = resolve_rig("h36m:S9").scaled(0.1)  # 100 x 100 px cameras
    save_rig(rig, folder / "rig.yaml")
    return folder / "rig.yaml", rig


def test_sources_and_resolution_fit(tmp_path, rig_file):
    video = write_video(tmp_path / "v.avi", 2, (100, 100))
    assert [source_kind(s) for s in ("/dev/video0", "2", "rtsp://cam/1", "http://h:8080/x.mjpg", str(video))] == [
        "device", "device", "stream", "stream", "file"]
    with pytest.raises(MvposeError, match="nope.mp4"):
        source_kind(str(tmp_path / "nope.mp4"))
    camera = rig_file[1][0]
    assert fit_camera(camera, 100, 100) == (camera, "")
    half, why = fit_camera(camera, 50, 50)
    assert (half.width, half.height) == (50, 50) and "scaled" in why
    np.testing.assert_allclose(half.K[0, 0], camera.K[0, 0] / 2)
    refused, why = fit_camera(camera, 100, 75)
    assert refused is None and "aspect ratio" in why and "100x75" in why
    assert fit_camera(camera, 50, 50, "refuse")[0] is None
    backoff = Backoff(0.1, 0.5)
    assert [backoff.next() for _ in range(5)] == [0.1, 0.2, 0.4, 0.5, 0.5]
    backoff.reset()
    assert backoff.next() == 0.1
    with pytest.raises(MvposeError, match="reconnect_min"):
        Backoff(1.0, 0.5)


def test_a_file_plays_at_its_rate_with_capture_stamps_that_never_go_back(tmp_path):
    stream = CameraStream(str(write_video(tmp_path / "v.avi", 10, (64, 48))))
    assert stream.open() and stream.fps == FPS
    tic, frames = time.monotonic(), []
    while (frame := stream.read()) is not None:
        frames.append(frame)
    assert len(frames) == 10 and time.monotonic() - tic >= 9 / FPS - 0.01  # paced, not as fast as decoded
    assert np.all(np.diff([f.stamp_ns for f in frames]) == 50_000_000)  # stamps at the file's rate
    assert frames[3].size == (64, 48) and abs(int(frames[3].rgb.mean()) - 30) <= 2
    assert stream.open()  # reopened (a camera reconnecting): stamps go on after the last one
    again = stream.read()
    assert again.index == 0 and again.stamp_ns >= frames[-1].stamp_ns + 50_000_000
    stream.close()
    fast = CameraStream(str(tmp_path / "v.avi"), real_rate=False)
    fast.open()
    tic = time.monotonic()
    while fast.read() is not None:
        pass
    assert time.monotonic() - tic < 9 / FPS


def test_the_capture_loop_reopens_a_stream_that_ends_and_sees_its_new_size(tmp_path):
    path = tmp_path / "v.avi"
    write_video(path, 4, (64, 48))
    events, frames = [], []

    def on_event(kind, text):
        events.append(kind)
        if kind == "ended" and events.count("ended") == 1:  # while the loop backs off, the camera changes mode
            os.replace(write_video(tmp_path / "small.avi", 3, (32, 24)), path)

    loop = CaptureLoop(CameraStream(str(path)), frames.append, on_event, Backoff(0.05, 0.05), at_end="reopen")
    loop.start()
    deadline = time.monotonic() + 30  # a condition, not a pause: generous for a loaded host
    while len(frames) < 7 and time.monotonic() < deadline:
        time.sleep(0.02)
    loop.stop()
    assert [f.size for f in frames[:7]] == [(64, 48)] * 4 + [(32, 24)] * 3
    assert np.all(np.diff([f.stamp_ns for f in frames]) > 0)
    assert events[:3] == ["opened", "ended", "opened"] and loop.counts["reconnects"] >= 1
    assert events[-1] == "stopped" and loop.finished
    once = CaptureLoop(CameraStream(str(path)), lambda f: None, lambda k, t: None, Backoff(), at_end="stop").start()
    once._thread.join(30)
    assert once.finished and once.counts == {"frames": 3, "opens": 1, "reconnects": 0, "stalls": 0,
                                             "open_failures": 0}
    with pytest.raises(MvposeError, match="at_end"):
        CaptureLoop(CameraStream(str(path)), print, print, Backoff(), at_end="loop")


# -- camera_node as a process, over real DDS ----------------------------------------------------------------


class Listener:
    """This test's subscriptions to one camera's topics (image, camera_info, status) on a free domain."""

    def __init__(self, name, cam):
        pytest.importorskip("rclpy", reason="rclpy is not installed")
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from ros_harness import RosDomain
        from sensor_msgs.msg import CameraInfo, CompressedImage
        from std_msgs.msg import String

        from mvpose_ros.ros.sync import stamp_ns

        self.ros = RosDomain(name)
        self.node = self.ros.node
        self.images, self.infos, self.status = [], [], []
        qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)

        def on_image(msg):
            rgb = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)
            self.images.append((stamp_ns(msg), msg.header.frame_id, msg.format, rgb.shape[1::-1]))

        self.node.create_subscription(CompressedImage, f"/{cam}/image_raw/compressed", on_image, qos)
        self.node.create_subscription(CameraInfo, f"/{cam}/camera_info",
                                      lambda m: self.infos.append((stamp_ns(m), m.width, m.k[0])), qos)
        self.node.create_subscription(String, f"/{cam}/camera_status",
                                      lambda m: self.status.append(json.loads(m.data)), latched)

    def spin_until(self, done, timeout):
        return self.ros.spin_until(done, timeout, step=0.02)

    def close(self):
        self.ros.close()


def start_camera_node(listener, params):
    """camera_node on the listener's domain; its output in a pipe (``stop`` returns it)."""
    from ros_harness import REPO

    args = [a for k, v in params.items() for a in ("-p", f"{k}:={v}")]
    return subprocess.Popen([sys.executable, "-m", "mvpose_ros.ros.nodes.camera_node", "--ros-args", *args],
                            cwd=REPO, env=listener.ros.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def stop(process):
    process.send_signal(2)
    try:
        out, _ = process.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        process.kill()
        out, _ = process.communicate()
    return out


def passes(stamps, gap_s=1.0):
    """Stamps split where they jump by more than ``gap_s``: one list per opening of the source."""
    cuts = [k + 1 for k, d in enumerate(np.diff(stamps)) if d > gap_s * 1e9]
    return [list(p) for p in np.split(np.asarray(stamps), cuts)]


def test_camera_node_process_reconnects_a_file_and_follows_its_resolution(tmp_path, rig_file):
    path = write_video(tmp_path / "cam.avi", 160, (100, 100))  # 8 s: this test's subscription matches meanwhile,
    # even on a loaded CI host (3 s was once not enough: no frame of the first opening arrived)
    listener = Listener("camera_node_file", "cam_2")
    process = start_camera_node(listener, {"source": path, "rig_file": rig_file[0], "camera": "cam_2",
                                           "reconnect_min": 1.5, "reconnect_max": 1.5, "status_period": 0.1})

    def opened(opens):
        return lambda: bool(listener.status) and listener.status[-1]["opens"] == opens

    def backed_off(opens):  # any status so far, not the last: a late one on a loaded host still counts
        return lambda: any(s["opens"] == opens and s["state"] == "reconnecting" for s in listener.status)

    # Each next file is put in place as soon as the node has opened the current one (it keeps reading the
    # open file; the path is read again at the reopening), not in the 1.5-s back-off: a status that
    # arrives late on a loaded host cannot make the node reopen the old file.
    try:
        assert listener.spin_until(opened(1), 30), stop(process)
        os.replace(write_video(tmp_path / "half.avi", 20, (50, 50)), path)  # the camera comes back at 50 x 50
        assert listener.spin_until(backed_off(1), 30), stop(process)  # the file ended: 1.5 s before reopening
        assert listener.spin_until(opened(2), 15), stop(process)
        os.replace(write_video(tmp_path / "wide.avi", 20, (100, 60)), path)  # another aspect ratio: refused
        assert listener.spin_until(backed_off(2), 15), stop(process)
        assert listener.spin_until(lambda: listener.status[-1]["dropped"]["refused_size"] >= 10, 15), stop(process)
        listener.spin_until(lambda: len(listener.infos) >= len(listener.images), 10)
    finally:
        log = stop(process)
        listener.close()
    stamps = [s for s, *_ in listener.images]
    first, second = passes(stamps)  # the first frames may go out before this test's subscription matched
    assert np.all(np.diff(stamps) > 0)  # capture stamps never go back, across the reopening
    assert len(second) == 20 and 1 <= len(first) <= 160 and stamps[len(first)] - first[-1] >= 1.5e9
    assert np.all(np.diff(first) == 50_000_000) and np.all(np.diff(second) == 50_000_000)  # the file's rate
    frame_id = rig_file[1][2].frame_id
    assert {i[1] for i in listener.images} == {frame_id}
    assert {i[2] for i in listener.images} == {"rgb8; jpeg compressed bgr8"}
    assert [i[3] for i in listener.images] == [(100, 100)] * len(first) + [(50, 50)] * 20  # JPEGs decode to size
    infos = {s: (w, k) for s, w, k in listener.infos}
    assert all(s in infos for s in stamps)  # every image has its camera_info, same capture stamp
    k0 = rig_file[1][2].K[0, 0]
    assert infos[first[-1]] == (100, pytest.approx(k0)) and infos[second[0]] == (50, pytest.approx(k0 / 2))
    last = listener.status[-1]
    assert last["reconnects"] >= 2 and last["published"] == 180 and "aspect ratio" in last["camera_info"]
    assert "intrinsics scaled" in log and "another aspect ratio" in log and "frames refused" in log


class MjpegServer:
    """An HTTP multipart MJPEG stream of 64 x 48 frames at about 25 fps that can be paused (a stall)."""

    def __init__(self):
        self.paused = threading.Event()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_GET(self):
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                k = 0
                try:
                    while not server.closed:
                        if server.paused.is_set():
                            time.sleep(0.02)
                            continue
                        data = cv2.imencode(".jpg", np.full((48, 64, 3), k % 250, np.uint8))[1].tobytes()
                        self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n"
                                         % len(data) + data + b"\r\n")
                        k += 1
                        time.sleep(0.04)
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self.closed = False
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_port}/stream.mjpg"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self):
        self.closed = True
        self.httpd.shutdown()
        self.httpd.server_close()


def test_camera_node_process_survives_a_stalled_http_stream(tmp_path):
    save_rig(resolve_rig("h36m:S9").scaled(0.064, 0.048), tmp_path / "rig.yaml")  # 64 x 48 as the stream
    server = MjpegServer()
    listener = Listener("camera_node_http", "cam_0")
    process = start_camera_node(listener, {"source": server.url, "rig_file": tmp_path / "rig.yaml",
                                           "stall_timeout": 0.5, "reconnect_min": 0.1, "status_period": 0.2})
    try:
        assert listener.spin_until(lambda: len(listener.images) >= 10, 30), stop(process)
        server.paused.set()  # the stream stalls: no frame, the connection stays open
        assert listener.spin_until(lambda: listener.status and listener.status[-1]["stalls"] >= 1, 10), stop(process)
        # reported after 0.5 s; after 1 s the read is given up and the stream reopened (while still stalled)
        assert listener.spin_until(lambda: listener.status[-1]["state"] == "reconnecting", 10), stop(process)
        before = len(listener.images)
        server.paused.clear()
        assert listener.spin_until(lambda: len(listener.images) >= before + 10, 20), stop(process)
    finally:
        log = stop(process)
        listener.close()
        server.close()
    stamps = [s for s, *_ in listener.images]
    assert np.all(np.diff(stamps) > 0)
    assert listener.status[-1]["reconnects"] >= 1 and listener.status[-1]["state"] == "streaming"
    assert "no frame from" in log and "reopening" in log


@pytest.mark.parametrize("params, named", [({"source": "missing.mp4"}, "missing.mp4"),
                                           ({"rig_camera": "nope"}, "rig_camera"),
                                           ({"camera": "9bad"}, "9bad")])
def test_camera_node_bad_parameters_exit_2_with_one_line(tmp_path, rig_file, params, named):
    pytest.importorskip("rclpy", reason="rclpy is not installed")
    from ros_harness import REPO

    video = write_video(tmp_path / "v.avi", 2, (100, 100))
    values = {"source": str(video), "rig_file": str(rig_file[0])} | params
    args = [a for k, v in values.items() for a in ("-p", f"{k}:={v}")]
    result = subprocess.run([sys.executable, "-m", "mvpose_ros.ros.nodes.camera_node", "--ros-args", *args],
                            cwd=tmp_path, capture_output=True, text=True, timeout=180,
                            env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert result.returncode == 2 and named in result.stderr
    assert result.stderr.strip().count("\n") == 0, result.stderr
