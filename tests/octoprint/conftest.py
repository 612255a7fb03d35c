"""A real OctoPrint (the one pip installed from PyPI) on localhost, with its
bundled virtual printer connected and the qr3d plugin loaded through its
entry point; started once per module.

The basedir is written before the first start so that nothing waits for a
person: a user ``admin`` (made with OctoPrint's own ``user add``) whose API
key the tests use, the first-run wizard off, autologin from localhost for
the browser, the online checks and the plugins that phone home disabled.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

octoprint_pkg = pytest.importorskip("octoprint", reason="OctoPrint is not installed (pip install '.[test]')")
requests = pytest.importorskip("requests")
websocket = pytest.importorskip("websocket")
import yaml  # noqa: E402  (OctoPrint's dependency)

OCTOPRINT = shutil.which("octoprint", path=os.path.dirname(sys.executable)) or "octoprint"
START_TIMEOUT_S = 90
USER, PASSWORD = "admin", "qr3d-test-password"
# bundled plugins that reach out to the internet or pop up first-run dialogs
DISABLED = ["tracking", "announcements", "softwareupdate", "pi_support", "firmware_check",
            "corewizard", "achievements", "backup", "discovery", "logging", "errortracking",
            "healthcheck", "classicwebcam", "file_check"]


def serve_command(base: Path, port: int) -> list[str]:
    cmd = [OCTOPRINT, "serve", "--basedir", str(base), "--host", "127.0.0.1", "--port", str(port)]
    if os.geteuid() == 0:
        cmd.append("--iknowwhatimdoing")           # CI runs as root; OctoPrint refuses it otherwise
    return cmd


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def write_basedir(base: Path) -> str:
    """The config and the user of a test OctoPrint; returns the API key."""
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    subprocess.run([OCTOPRINT, "--basedir", str(base), "user", "add", USER, "--password",
                    PASSWORD, "--admin"], check=True, env=env, capture_output=True, timeout=120)
    users_file = base / "users.yaml"
    users = yaml.safe_load(users_file.read_text())
    key = secrets.token_hex(16).upper()
    users[USER]["apikey"] = key
    users_file.write_text(yaml.safe_dump(users))
    config = yaml.safe_load((base / "config.yaml").read_text()) if (base / "config.yaml").exists() else {}
    config = config or {}
    config.setdefault("server", {}).update({
        "firstRun": False,
        "onlineCheck": {"enabled": False},
        "pluginBlacklist": {"enabled": False},
    })
    config.setdefault("accessControl", {}).update({
        "autologinLocal": True, "autologinAs": USER, "autologinHeadsupAcknowledged": True,
    })
    config.setdefault("plugins", {}).update({
        "_disabled": DISABLED,
        "virtual_printer": {"enabled": True},
    })
    config["serial"] = {"port": "VIRTUAL", "baudrate": 250000, "autoconnect": True}
    (base / "config.yaml").write_text(yaml.safe_dump(config))
    return key


class OctoPrint:
    """The running server: REST calls with the API key, and its push
    messages (events, slicing progress) collected from its websocket."""

    def __init__(self, url: str, key: str, base: Path, proc: subprocess.Popen):
        self.url, self.key, self.base, self.proc = url, key, base, proc
        self.http = requests.Session()
        self.http.headers["X-Api-Key"] = key
        self.messages: list[dict] = []
        self._cond = threading.Condition()
        self._ws = None

    def get(self, path: str, **kw):
        return self.http.get(self.url + path, timeout=30, **kw)

    def post(self, path: str, **kw):
        return self.http.post(self.url + path, timeout=60, **kw)

    def put(self, path: str, **kw):
        return self.http.put(self.url + path, timeout=60, **kw)

    def patch(self, path: str, **kw):
        return self.http.patch(self.url + path, timeout=60, **kw)

    def delete(self, path: str, **kw):
        return self.http.delete(self.url + path, timeout=60, **kw)

    @property
    def uploads(self) -> Path:
        return self.base / "uploads"

    # --------------------------------------------------------- push messages

    def listen(self) -> None:
        """Subscribe to OctoPrint's socket as the admin (a passive login gives the session)."""
        login = self.post("/api/login", json={"passive": True})
        login.raise_for_status()
        ws_url = self.url.replace("http://", "ws://") + "/sockjs/websocket"
        self._ws = websocket.create_connection(ws_url, timeout=10)
        self._ws.send(json.dumps({"auth": f"{login.json()['name']}:{login.json()['session']}"}))
        threading.Thread(target=self._receive, daemon=True).start()

    def _receive(self) -> None:
        ws = self._ws
        while True:
            try:
                raw = ws.recv()
            except Exception:
                return
            if not raw:
                continue
            try:
                msg = json.loads(raw)
            except ValueError:
                continue
            with self._cond:
                self.messages.append(msg)
                self._cond.notify_all()

    def mark(self) -> int:
        with self._cond:
            return len(self.messages)

    def wait_for(self, match, *, since: int = 0, timeout: float = 120.0) -> dict:
        """The first push message from index `since` on for which match(msg) is true."""
        deadline = time.monotonic() + timeout
        i = since
        with self._cond:
            while True:
                while i < len(self.messages):
                    if match(self.messages[i]):
                        return self.messages[i]
                    i += 1
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no matching OctoPrint message within {timeout:.0f} s")
                self._cond.wait(left)

    def wait_event(self, types: tuple[str, ...], *, since: int, timeout: float = 120.0,
                   where=lambda p: True) -> dict:
        msg = self.wait_for(lambda m: "event" in m and m["event"]["type"] in types
                            and where(m["event"]["payload"] or {}), since=since, timeout=timeout)
        return msg["event"]

    def messages_since(self, since: int) -> list[dict]:
        with self._cond:
            return list(self.messages[since:])

    def close(self) -> None:
        if self._ws is not None:
            self._ws.close()


def _wait_up(op: OctoPrint, log: Path) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if op.proc.poll() is not None:
            raise RuntimeError(f"OctoPrint exited ({op.proc.returncode}):\n{log.read_text()[-4000:]}")
        try:
            if op.get("/api/version").status_code == 200:
                break
        except requests.ConnectionError:
            pass
        time.sleep(0.5)
    else:
        raise RuntimeError(f"OctoPrint did not answer within {START_TIMEOUT_S} s:\n"
                           f"{log.read_text()[-4000:]}")
    while time.monotonic() < deadline:
        state = op.get("/api/connection").json()["current"]["state"]
        if state == "Operational":
            return
        if state in ("Closed", "Offline"):
            op.post("/api/connection", json={"command": "connect", "port": "VIRTUAL"})
        time.sleep(0.5)
    raise RuntimeError("the virtual printer did not connect")


@pytest.fixture(scope="module")
def octoprint(tmp_path_factory):
    base = tmp_path_factory.mktemp("octoprint")
    key = write_basedir(base)
    port = _free_port()
    log = base / "serve.log"
    env = dict(os.environ, PYTHONWARNINGS="ignore",
               TMPDIR=str(base / "tmp"))          # OctoPrint's and the plugin's temporary files
    (base / "tmp").mkdir()
    with open(log, "wb") as out:
        proc = subprocess.Popen(serve_command(base, port), stdout=out, stderr=subprocess.STDOUT,
                                env=env, start_new_session=True)
    op = OctoPrint(f"http://127.0.0.1:{port}", key, base, proc)
    try:
        _wait_up(op, log)
        op.listen()
        yield op
    finally:
        op.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)       # its own session: the server and its workers
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
