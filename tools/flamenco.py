"""Flamenco (Blender Studio's render-farm manager) on this machine, for the farm test and by hand.

    python tools/flamenco.py build        build or reuse build/flamenco/flamenco-{manager,worker}
    python tools/flamenco.py farm [DIR]    start a Manager and two Workers on loopback, until Ctrl-C

The binaries are built with Go from Flamenco's source tarball (``$FLAMENCO_SRC``, else
``shared/flamenco/flamenco-src.tar.gz`` next to the repository or above it, as the project keeps
it) and
cached in ``build/flamenco/`` (ignored by git) together with the tarball's SHA-256, so a rebuild
happens only when the source changes. Go fetches the modules from the Go module proxy (about two
minutes the first time on two cores; Go's own caches make later builds take seconds).

:class:`LocalFarm` starts a Manager (SQLite, no web app, the ``caustic-bake`` job type from
``contrib/flamenco/`` in its ``scripts/`` folder, the variable ``caustic_python`` set to this
Python) and Workers (each with its own home folder and name) in a temporary folder, all on
127.0.0.1, and talks to the Manager's REST API (``pkg/api/flamenco-openapi.yaml``).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import subprocess
import sys
import tarfile
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BUILD = ROOT / "build" / "flamenco"
JOB_TYPE = ROOT / "contrib" / "flamenco" / "caustic-bake.js"
BINARIES = ("flamenco-manager", "flamenco-worker")


class FlamencoUnavailable(RuntimeError):
    """Neither cached binaries nor what builds them (the source tarball and Go) are here."""


def source_tarball() -> Path | None:
    candidates = [os.environ.get("FLAMENCO_SRC", "")]
    for up in (ROOT.parent, ROOT.parent.parent, Path("/work")):  # /work: the project's machines
        candidates.append(str(up / "shared" / "flamenco" / "flamenco-src.tar.gz"))
    for c in candidates:
        if c and os.path.isfile(c):
            return Path(c)
    return None


def go_tool() -> str | None:
    return shutil.which("go") or next((g for g in ("/usr/local/go/bin/go",) if os.path.isfile(g)), None)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def build(log=sys.stderr) -> dict[str, Path]:
    """The Manager and Worker binaries: reused from build/flamenco/ when they were built from the
    same source tarball, else built (raises FlamencoUnavailable when that cannot be done)."""
    paths = {name: BUILD / name for name in BINARIES}
    stamp = BUILD / "SOURCE.sha256"
    src = source_tarball()
    have = all(p.is_file() and os.access(p, os.X_OK) for p in paths.values())
    if have and (src is None or (stamp.is_file() and stamp.read_text().strip() == _sha256(src))):
        return paths
    if src is None:
        raise FlamencoUnavailable("no Flamenco source (set FLAMENCO_SRC to flamenco-src.tar.gz)")
    go = go_tool()
    if go is None:
        raise FlamencoUnavailable("no Go toolchain to build Flamenco with (https://go.dev/dl/)")
    BUILD.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=BUILD) as tmp:
        with tarfile.open(src) as tar:
            tar.extractall(tmp, filter="data")
        tree = Path(tmp) / "flamenco"
        env = dict(os.environ, CGO_ENABLED="0")
        for name in BINARIES:
            print(f"flamenco: building {name} with {go}", file=log)
            r = subprocess.run(
                [go, "build", "-o", str(BUILD / name), f"./cmd/{name}"],
                cwd=tree,
                env=env,
                capture_output=True,
                text=True,
            )
            if r.returncode != 0:
                raise FlamencoUnavailable(f"go build {name} failed:\n{r.stderr[-3000:]}")
    stamp.write_text(_sha256(src) + "\n")
    return paths


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalFarm:
    """A Manager and ``workers`` Workers on 127.0.0.1 in ``folder`` (a context manager)."""

    def __init__(self, folder, workers: int = 2, python: str | None = None, env: dict | None = None):
        self.folder = Path(folder)
        self.n_workers = workers
        self.python = python or sys.executable
        self.env = env or {}
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.shared = self.folder / "shared"
        self.procs: list[subprocess.Popen] = []
        self.logs: list[Path] = []

    # --- processes ----------------------------------------------------------------------------------------
    def start(self, binaries: dict[str, Path] | None = None, timeout: float = 60.0) -> LocalFarm:
        binaries = binaries or build()
        manager_dir = self.folder / "manager"
        (manager_dir / "scripts").mkdir(parents=True)
        self.shared.mkdir(parents=True)
        manager = manager_dir / "flamenco-manager"
        shutil.copy2(binaries["flamenco-manager"], manager)  # scripts/ is looked up next to the binary
        shutil.copy2(JOB_TYPE, manager_dir / "scripts" / JOB_TYPE.name)
        config = {
            "_meta": {"version": 3},
            "manager_name": "caustic_addon test farm",
            "database": str(manager_dir / "flamenco-manager.sqlite"),
            "listen": f"127.0.0.1:{self.port}",
            "autodiscoverable": False,
            "local_manager_storage_path": str(manager_dir / "storage"),
            "shared_storage_path": str(self.shared),
            "shaman": {"enabled": False},
            "task_timeout": "5m",
            "worker_timeout": "1m",
            "blocklist_threshold": 3,
            "task_fail_after_softfail_count": 3,
            "variables": {"caustic_python": {"values": [{"platform": "all", "value": self.python}]}},
        }
        (manager_dir / "flamenco-manager.yaml").write_text(json.dumps(config, indent=2))  # JSON is YAML
        self._spawn([str(manager)], manager_dir, "manager")
        self._wait(lambda: self.get("/api/v3/version"), timeout, "the Manager to answer")
        for i in range(self.n_workers):
            wdir = self.folder / f"worker{i + 1}"
            (wdir / "home").mkdir(parents=True)
            wcfg = {"manager_url": self.url + "/", "task_types": ["blender", "misc"]}
            (wdir / "flamenco-worker.yaml").write_text(json.dumps(wcfg))
            env = {"FLAMENCO_HOME": str(wdir / "home"), "FLAMENCO_WORKER_NAME": f"worker{i + 1}"}
            self._spawn([str(binaries["flamenco-worker"])], wdir, f"worker{i + 1}", env)
        self._wait(lambda: self.awake_workers() >= self.n_workers, timeout, "the Workers to sign on")
        return self

    def _spawn(self, cmd, cwd, name, env=None):
        log = self.folder / f"{name}.log"
        self.logs.append(log)
        full_env = dict(os.environ, **self.env, **(env or {}))
        with open(log, "wb") as fh:
            proc = subprocess.Popen(cmd, cwd=cwd, env=full_env, stdout=fh, stderr=subprocess.STDOUT)
        self.procs.append(proc)
        return proc

    def _wait(self, ready, timeout, what):
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            for p in self.procs:
                if p.poll() is not None:
                    what = f"{Path(p.args[0]).name} exited with {p.returncode}"
                    raise RuntimeError(f"{what}:\n{self.tail()}")
            try:
                if ready():
                    return
            except (OSError, urllib.error.URLError, ValueError):
                pass
            time.sleep(0.5)
        raise TimeoutError(f"waited {timeout:.0f} s for {what}:\n{self.tail()}")

    def tail(self, n: int = 3000) -> str:
        out = []
        for log in self.logs:
            if log.exists():
                out.append(f"--- {log.name}\n" + log.read_text(errors="replace")[-n:])
        return "\n".join(out)

    def stop(self):
        for p in reversed(self.procs):
            if p.poll() is None:
                p.terminate()
        for p in reversed(self.procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self.procs = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()

    # --- the REST API ------------------------------------------------------------------------------------
    def request(self, method: str, path: str, body=None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path, data=data, method=method)
        req.add_header("Accept", "application/json")
        if data is not None:
            req.add_header("Content-Type", "application/json")
        with urllib.request.urlopen(req, timeout=30) as resp:
            text = resp.read().decode()
        return json.loads(text) if text.strip() else None

    def get(self, path: str):
        return self.request("GET", path)

    def awake_workers(self) -> int:
        workers = self.get("/api/v3/worker-mgt/workers")["workers"]
        return sum(1 for w in workers if w.get("status") == "awake")

    def submit(self, job_type: str, name: str, settings: dict) -> dict:
        body = {
            "name": name,
            "type": job_type,
            "priority": 50,
            "submitter_platform": "manager",
            "settings": settings,
        }
        try:
            return self.request("POST", "/api/v3/jobs", body)
        except urllib.error.HTTPError as exc:
            raise RuntimeError(f"job submission refused ({exc.code}): {exc.read().decode()}") from None

    def wait_job(self, job_id: str, timeout: float = 600.0) -> dict:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            job = self.get(f"/api/v3/jobs/{job_id}")
            if job["status"] in ("completed", "failed", "canceled"):
                return job
            time.sleep(1.0)
        raise TimeoutError(f"job {job_id} not done after {timeout:.0f} s:\n{self.tail()}")

    def tasks(self, job_id: str) -> list[dict]:
        return self.get(f"/api/v3/jobs/{job_id}/tasks")["tasks"]

    def task(self, task_id: str) -> dict:
        return self.get(f"/api/v3/tasks/{task_id}")


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in ("build", "farm"):
        print(__doc__)
        return 2
    try:
        binaries = build()
    except FlamencoUnavailable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if argv[0] == "build":
        for name, path in binaries.items():
            print(f"{name}: {path}")
        return 0
    folder = Path(argv[1]) if len(argv) > 1 else Path(tempfile.mkdtemp(prefix="flamenco-farm-"))
    with LocalFarm(folder, env={"PYTHONPATH": str(ROOT)}) as farm:
        farm.start(binaries)
        print(f"Manager {farm.url} (API {farm.url}/api/v3), 2 Workers; shared storage {farm.shared}")
        print("Ctrl-C stops them.")
        try:
            while True:
                time.sleep(1)
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
