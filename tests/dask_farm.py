"""A farm as the README starts one: real ``dask scheduler`` and ``dask worker``
processes, with nothing of the project on their path.

They run the ``dask`` command of the Python running the tests (its
environment has dask, numpy and embreex, not this checkout), from an empty
folder, without ``PYTHONPATH``, bound to loopback (HTTP servers too).
"""
import os
import pathlib
import signal
import socket
import subprocess
import sys
import time


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def dask_command():
    """The ``dask`` console script beside this Python."""
    exe = pathlib.Path(sys.executable).with_name("dask")
    if not exe.exists():
        raise RuntimeError(f"no dask command beside {sys.executable}")
    return str(exe)


def clean_env():
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"
           and not k.startswith("DASK_")}
    env["OMP_NUM_THREADS"] = "1"
    return env


class Farm:
    """``Farm(folder, workers=2, tls=None)``: a scheduler and ``workers`` worker
    processes (one ``dask worker --nworkers`` command, with its nanny); ``address``,
    ``close()``.  ``tls=(cert, key)``: as the README's TLS set-up (the cert its own CA)."""

    def __init__(self, folder, workers=2, timeout=60.0, tls=None):
        self.folder = pathlib.Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        scheme = "tls" if tls else "tcp"
        self.address = f"{scheme}://127.0.0.1:{self.port}"
        sec = (["--tls-ca-file", str(tls[0]), "--tls-cert", str(tls[0]), "--tls-key",
                str(tls[1])] if tls else [])
        self.procs = []
        self.logs = []
        self._start("scheduler", ["scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                                  "--protocol", scheme, "--no-dashboard",
                                  "--dashboard-address", "127.0.0.1:0"] + sec)
        self._wait_port(timeout)
        self._start("worker", ["worker", self.address, "--nthreads", "1", "--nworkers",
                               str(workers), "--host", "127.0.0.1", "--no-dashboard",
                               "--dashboard-address", "127.0.0.1:0"] + sec)

    def _start(self, name, args):
        log = open(self.folder / f"{name}.log", "wb")
        self.logs.append(log)
        self.procs.append(subprocess.Popen([dask_command()] + args, cwd=self.folder,
                                           env=clean_env(), stdout=log,
                                           stderr=subprocess.STDOUT,
                                           start_new_session=True))

    def _wait_port(self, timeout):
        deadline = time.time() + timeout
        while time.time() < deadline:
            if self.procs[0].poll() is not None:
                raise RuntimeError("dask scheduler exited: " + self.log("scheduler"))
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.5):
                    return
            except OSError:
                time.sleep(0.2)
        raise RuntimeError("dask scheduler did not start: " + self.log("scheduler"))

    def log(self, name):
        for f in self.logs:
            f.flush()
        return (self.folder / f"{name}.log").read_text(errors="replace")[-4000:]

    def pids(self):
        """Process ids of the scheduler and worker commands and all their children."""
        out = set()
        for p in self.procs:
            out.add(p.pid)
            out |= _descendants(p.pid)
        return out

    def close(self):
        for p in reversed(self.procs):
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for p in self.procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(10)
        for f in self.logs:
            f.close()


def _descendants(pid):
    kids = set()
    for d in pathlib.Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid:
                kids.add(int(d.name))
    out = set(kids)
    for k in kids:
        out |= _descendants(k)
    return out


def listening_addresses(pids):
    """``{(ip, port)}`` of the TCP sockets (IPv4 and IPv6) that processes ``pids``
    listen on (Linux: /proc/net/tcp*, matched through the processes' fds)."""
    inodes = set()
    for pid in pids:
        fd_dir = pathlib.Path(f"/proc/{pid}/fd")
        try:
            for fd in fd_dir.iterdir():
                try:
                    target = os.readlink(fd)
                except OSError:
                    continue
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
        except OSError:
            continue
    out = set()
    for table in ("tcp", "tcp6"):
        try:
            lines = pathlib.Path(f"/proc/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if f[3] != "0A" or f[9] not in inodes:          # 0A: LISTEN
                continue
            ip_hex, port_hex = f[1].split(":")
            out.add((_ip(ip_hex), int(port_hex, 16)))
    return out


def _ip(h):
    if len(h) == 8:
        return ".".join(str(int(h[i:i + 2], 16)) for i in (6, 4, 2, 0))
    words = [h[i:i + 8] for i in range(0, 32, 8)]
    raw = b"".join(bytes.fromhex(w)[::-1] for w in words)
    return socket.inet_ntop(socket.AF_INET6, raw)
