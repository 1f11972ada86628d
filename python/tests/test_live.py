"""fringecast.Live against a running `fringecast serve`: the frames it decodes from the
low-latency channel are, bit for bit, frames that `fringecast decode` gets from the server's own
recording of the same stream (--record); bad URLs, tokens, servers that are not fringecast's,
silence and the end of the stream raise clear errors."""

import base64
import hashlib
import signal
import socket
import subprocess
import threading
from pathlib import Path
from types import TracebackType
from typing import Dict, Iterator, List, Optional, Tuple, Type

import numpy as np
import pytest

import fringecast as fc
from conftest import cli_path, run_cli

pytestmark = pytest.mark.skipif(not fc.HAS_VIDEO, reason="built without the video feature")


class Server:
    """`fringecast serve --listen 127.0.0.1:0 ARGS` (as crates/cli/tests/serve.rs starts it):
    the address from its ready line; SIGTERM on stop."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen(
            [str(cli_path()), "serve", "--listen", "127.0.0.1:0", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
        )
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline().decode()
        # keep draining, so that the pipe never closes under the server
        out = self.proc.stdout
        threading.Thread(target=lambda: [None for _ in out], daemon=True).start()
        if "http://" not in line:
            self.proc.kill()
            raise AssertionError(f"no address in the ready line {line!r}")
        self.addr = line.split("http://", 1)[1].split("/", 1)[0]

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=120)

    def __enter__(self) -> "Server":
        return self

    def __exit__(
        self,
        t: Optional[Type[BaseException]],
        e: Optional[BaseException],
        tb: Optional[TracebackType],
    ) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def test_live_frames_are_the_servers_recorded_frames(tmp_path: Path) -> None:
    rec = tmp_path / "rec.mp4"
    got: List[Tuple[int, bytes, bytes]] = []
    with Server("--source", "sim:sphere@320x240", "--loop-frames", "4", "--record", str(rec)) as srv:
        url = f"ws://{srv.addr}/ws/sphere"
        # a second client that reads nothing until the server has gone
        late = fc.Live(url, timeout=120)
        with fc.Live(url, timeout=120) as live:
            assert (live.stream, live.size, live.codec) == ("sphere", (320, 240), "h264")
            assert live.fps > 0 and live.index is None
            assert live.calibration.camera_size == (320, 240)
            for f in live:
                assert f.xyz.shape == (240, 320, 3) and f.xyz.dtype == np.float32
                assert f.valid > 0 and f.valid == int(f.mask.sum())
                assert live.index is not None and live.capture_time_us is not None
                got.append((live.index, f.xyz.tobytes(), f.texture.tobytes()))
                if len(got) == 6:
                    break
        assert live.closed
        with pytest.raises(StopIteration):
            next(live)
        assert srv.stop() == 0
        # the server went away: what the late client holds, then the end, clearly
        with pytest.raises(fc.StreamError, match="stream ended"):
            for _ in late:
                pass
        with pytest.raises(fc.StreamError, match="stream ended"):
            next(late)
        late.close()
    indices = [g[0] for g in got]
    assert indices == sorted(set(indices)), indices
    # the sphere moves: the frames differ (so that matching them below means something)
    assert len({g[1] for g in got}) == len(got)
    out = tmp_path / "dec"
    run_cli("decode", str(rec), "--xyz", "--out", str(out))
    want = [np.load(p).tobytes() for p in sorted(out.glob("frame_*_xyz.npy"))]
    assert len(want) >= len(got)
    pos = -1
    for index, xyz, _ in got:
        later = [i for i in range(pos + 1, len(want)) if want[i] == xyz]
        assert later, f"live frame {index} is not among the recorded frames after {pos}"
        pos = later[0]
    # and the texture of the same frames through the package's own recording reader
    recorded = [(f.xyz.tobytes(), f.texture.tobytes()) for f in fc.Video(rec)]
    for _, xyz, tex in got:
        assert (xyz, tex) in recorded


@pytest.fixture(scope="module")
def token_server() -> Iterator[str]:
    with Server("--source", "sim:sphere@160x120", "--loop-frames", "2", "--token", "s3cret") as srv:
        yield srv.addr
        srv.stop()


def test_token_unknown_stream_and_bad_urls(token_server: str) -> None:
    url = f"ws://{token_server}/ws/sphere"
    with pytest.raises(fc.StreamError, match="HTTP 401: the server wants a token"):
        fc.Live(url)
    with pytest.raises(fc.StreamError, match="HTTP 401: the server refused the token"):
        fc.Live(url, token="guess")
    with pytest.raises(fc.StreamError, match="HTTP 404: no such stream"):
        fc.Live(f"ws://{token_server}/ws/nothere", token="s3cret")
    with fc.Live(url, token="s3cret", timeout=120) as live:
        f = next(live)
        assert f.xyz.shape == (120, 160, 3) and live.index is not None
    for bad, why in [
        (f"http://{token_server}/ws/sphere", "scheme http://"),
        (f"wss://{token_server}/ws/sphere", "wss:// \\(TLS\\) is not supported"),
        (f"ws://{token_server}", "names no stream"),
        ("not a url", "is not a URL"),
    ]:
        with pytest.raises(fc.InvalidInputError, match=why):
            fc.Live(bad)
    for t in (0.0, -1.0, float("nan")):
        with pytest.raises(fc.InvalidInputError, match="timeout is"):
            fc.Live(url, timeout=t)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def test_nothing_listening_raises() -> None:
    with pytest.raises(fc.StreamError, match="cannot connect"):
        fc.Live(f"ws://127.0.0.1:{free_port()}/ws/sphere", timeout=5)


class FakeServer:
    """A TCP server on loopback that answers each connection with `reply(request)`, then keeps
    the connection open until closed."""

    def __init__(self, reply: Optional[bytes] = None, websocket_text: Optional[bytes] = None):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(4)
        self.port = self.sock.getsockname()[1]
        self.conns: List[socket.socket] = []
        self.reply = reply
        self.text = websocket_text
        threading.Thread(target=self.serve, daemon=True).start()

    def serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)
            req = b""
            while b"\r\n\r\n" not in req:
                chunk = conn.recv(4096)
                if not chunk:
                    break
                req += chunk
            if self.reply is not None:
                conn.sendall(self.reply)
            elif self.text is not None:
                key = [
                    ln.split(b":", 1)[1].strip()
                    for ln in req.split(b"\r\n")
                    if ln.lower().startswith(b"sec-websocket-key:")
                ][0]
                magic = b"258EAFA5-E914-47DA-95CA-C5AB0DC85B11"
                accept = base64.b64encode(hashlib.sha1(key + magic).digest())
                conn.sendall(
                    b"HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\n"
                    b"Connection: Upgrade\r\nSec-WebSocket-Accept: " + accept + b"\r\n\r\n"
                )
                conn.sendall(bytes([0x81, len(self.text)]) + self.text)
            # else: silence

    def close(self) -> None:
        self.sock.close()
        for c in self.conns:
            c.close()


@pytest.mark.parametrize(
    "server,why",
    [
        (dict(reply=b"HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\n\r\n"), "HTTP 404"),
        (dict(reply=b"SSH-2.0-OpenSSH_9.2\r\n\r\n"), "handshake failed"),
        (dict(websocket_text=b'{"hello": "world"}'), "not a fringecast stream: .*not the init"),
        (dict(websocket_text=b"hello"), "not a fringecast stream: .*not JSON"),
        (dict(websocket_text=b'{"type": "init", "protocol": 7}'), "protocol version 7"),
    ],
)
def test_servers_that_are_not_fringecast_are_named(server: Dict[str, bytes], why: str) -> None:
    s = FakeServer(**server)
    try:
        with pytest.raises(fc.StreamError, match=why):
            fc.Live(f"ws://127.0.0.1:{s.port}/ws/sphere", timeout=30)
    finally:
        s.close()


def test_a_silent_server_times_out() -> None:
    s = FakeServer()
    try:
        with pytest.raises(fc.StreamTimeout, match="handshake did not finish"):
            fc.Live(f"ws://127.0.0.1:{s.port}/ws/sphere", timeout=0.3)
        # StreamTimeout is a StreamError and a TimeoutError
        assert issubclass(fc.StreamTimeout, fc.StreamError)
        assert issubclass(fc.StreamTimeout, TimeoutError)
    finally:
        s.close()
