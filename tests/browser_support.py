"""What the browser test needs: Debian's Chromium, a throw-away JupyterLab server on 127.0.0.1, its teardown.

No browser is ever downloaded: Playwright drives the system's ``chromium`` through ``executable_path``.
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
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

#: Chromium's switches: headless, no sandbox (containers run as root), and nothing that phones home.
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def find_chromium() -> str | None:
    """The system's Chromium: ``chromium`` on PATH, else /usr/bin/chromium; None when there is neither."""
    found = shutil.which("chromium")
    if found:
        return found
    fallback = Path("/usr/bin/chromium")
    return str(fallback) if fallback.exists() else None


def require_chromium() -> str:
    """Chromium's path; skip the test without it, except under CI (CI=true), where a missing browser fails."""
    path = find_chromium()
    if path is None:
        reason = (
            "Chromium is not installed (no `chromium` on PATH, no /usr/bin/chromium); "
            "install Debian's package with `apt-get install -y chromium`"
        )
        if os.environ.get("CI", "").strip().lower() == "true":
            pytest.fail(f"CI=true but {reason}")
        pytest.skip(reason)
    return path


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class JupyterLab:
    """A JupyterLab server started by the test in ``root`` on 127.0.0.1 with a random token and no browser.

    Its configuration, data, settings and workspaces live in ``state`` (so the user's own JupyterLab settings
    cannot interfere), with the news and update checks and the notebook's windowing switched off. ``env`` adds
    environment variables for the server and its kernels. Use as a context manager; leaving it stops the
    server and every kernel it started.
    """

    def __init__(self, root: Path, state: Path, env: dict[str, str] | None = None):
        self.root = Path(root)
        self.state = Path(state)
        self.port = free_port()
        self.token = secrets.token_hex(16)
        self.extra_env = dict(env or {})
        self.process: subprocess.Popen | None = None
        self.log_path = self.state / "jupyterlab.log"

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def url(self, path: str) -> str:
        """An address on the server with the token, e.g. ``url("lab/tree/x.ipynb")``."""
        sep = "&" if "?" in path else "?"
        return f"{self.base_url}/{path.lstrip('/')}{sep}token={self.token}"

    def _environment(self) -> dict[str, str]:
        settings = self.state / "lab-settings"
        notification = settings / "@jupyterlab" / "apputils-extension" / "notification.jupyterlab-settings"
        notification.parent.mkdir(parents=True, exist_ok=True)
        notification.write_text(json.dumps({"fetchNews": "false", "checkForUpdates": False}))
        # Render every cell: with windowing, a cell scrolled out of view leaves the DOM and a locator misses
        # it.
        tracker = settings / "@jupyterlab" / "notebook-extension" / "tracker.jupyterlab-settings"
        tracker.parent.mkdir(parents=True, exist_ok=True)
        tracker.write_text(json.dumps({"windowingMode": "none"}))
        env = dict(os.environ)
        env.update(
            {
                "JUPYTER_CONFIG_DIR": str(self.state / "config"),
                "JUPYTER_DATA_DIR": str(self.state / "data"),
                "JUPYTER_RUNTIME_DIR": str(self.state / "runtime"),
                "JUPYTERLAB_SETTINGS_DIR": str(settings),
                "JUPYTERLAB_WORKSPACES_DIR": str(self.state / "workspaces"),
                "IPYTHONDIR": str(self.state / "ipython"),
                # The kernel must find this interpreter's packages first.
                "PATH": os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")]),
            }
        )
        env.update(self.extra_env)
        return env

    def start(self, timeout: float = 60.0) -> None:
        """Start the server and wait until its API answers (RuntimeError with the server's log otherwise)."""
        self.state.mkdir(parents=True, exist_ok=True)
        command = [
            sys.executable,
            "-m",
            "jupyterlab",
            "--no-browser",
            "--ip=127.0.0.1",
            f"--port={self.port}",
            "--port-retries=0",
            f"--IdentityProvider.token={self.token}",
            f"--ServerApp.root_dir={self.root}",
            "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
        ]
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            command.append("--allow-root")  # containers and CI machines often run as root
        log = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        self._log_file = log
        # A session of its own: on teardown the whole group (server and kernels) can be stopped by its id.
        self.process = subprocess.Popen(
            command,
            cwd=self.root,
            env=self._environment(),
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(
                    f"jupyter lab exited with code {self.process.returncode}:\n{self.server_log()}"
                )
            try:
                with urllib.request.urlopen(self.url("api/status"), timeout=2) as response:
                    if response.status == 200:
                        return
            except (urllib.error.URLError, ConnectionError, TimeoutError):
                pass
            time.sleep(0.25)
        raise RuntimeError(
            f"jupyter lab did not answer on {self.base_url} within {timeout:.0f} s:\n{self.server_log()}"
        )

    def api(self, path: str):
        """GET a JSON answer from the server's REST API, e.g. ``api("api/kernels")``."""
        with urllib.request.urlopen(self.url(path), timeout=5) as response:
            return json.loads(response.read())

    def wait_for_connected_kernel(self, timeout: float = 60.0) -> dict:
        """Wait until a kernel is idle with a browser connected to it, and return its model.

        The notebook's own toolbar says "idle" before its kernel has even started, so the server is asked.
        """
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                kernels = self.api("api/kernels")
            except urllib.error.HTTPError as error:
                # jupyter_server answers 500 when it lists a kernel that is still starting (its last_activity
                # is not set yet: a TraitError in its kernel model); a moment later the list is whole.
                if error.code < 500:
                    raise
                kernels = []
            for kernel in kernels:
                if kernel.get("execution_state") == "idle" and kernel.get("connections", 0) >= 1:
                    return kernel
            time.sleep(0.25)
        raise RuntimeError(
            f"no kernel was idle with a browser connected within {timeout:.0f} s:\n{self.server_log()}"
        )

    def server_log(self, tail: int = 4000) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-tail:]
        except FileNotFoundError:
            return ""

    def stop(self, timeout: float = 15.0) -> None:
        """Terminate the server (it shuts its kernels down), wait, and kill its process group on a
        time-out."""
        process, self.process = self.process, None
        if process is None:
            return
        try:
            if process.poll() is None:
                process.terminate()
                try:
                    process.wait(timeout=timeout)
                except subprocess.TimeoutExpired:
                    os.killpg(process.pid, signal.SIGKILL)
                    process.wait(timeout=timeout)
            # Kernels that outlived their server (they share its process group) go too.
            try:
                os.killpg(process.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        finally:
            self._log_file.close()

    def __enter__(self) -> JupyterLab:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
