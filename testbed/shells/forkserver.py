"""A preloaded fork server: the roles of a run start in milliseconds, not seconds.

A role process started from scratch spends about a second of CPU importing numpy, numba,
scipy, networkx and Zenoh and loading numba's cached kernels (an agent that runs the learned
model: 0.65 s more); twelve of them at once on two cores took 6-13 s from a phase's start to
its first step. The fork server (``python -m fedgrid.testbed.shells.forkserver FD``) pays
that once: it imports every role's code, warms the kernels, then forks one child per request.
A child is what ``python -m MODULE ARGS`` would be (its own session, stdin ``/dev/null``,
stdout and stderr to the log file it was handed, the environment and working directory of
the request, the requested file descriptors at their numbers) and runs ``MODULE.main(ARGS)``,
exiting with what it returns. Only modules under ``fedgrid.testbed.shells`` are served.

Protocol (one ``AF_UNIX`` ``SOCK_SEQPACKET`` socket, one JSON object per message, file
descriptors alongside with ``SCM_RIGHTS``):

==========  =========  ==========================================  =====================
from        op         fields                                      descriptors
==========  =========  ==========================================  =====================
server      ready      pid, preload_s (s), threads                 -
client      spawn      argv, env, cwd, fds (numbers in the child)  log file, then fds
server      spawned    pid                                         pidfd of the child
server      refused    what                                        -
server      exit       pid, status (``os.waitpid``'s)              -
==========  =========  ==========================================  =====================

The client (``ForkServer``, in the orchestrator) gets a ``ForkedProcess`` per child, with
``subprocess.Popen``'s interface (``pid``, ``poll``, ``wait``, ``send_signal``, ``kill``,
``terminate``, ``returncode``): signals go through the child's pidfd (never to a recycled
pid), its exit status comes from the server, which reaps it at once. The server dies with
the orchestrator (``PR_SET_PDEATHSIG``), and every child with the server, so nothing
outlives a killed orchestrator. If the server is gone, a child's end is still seen (its
pidfd) and reported as SIGKILL, which is what its death signal is; new children then start
from scratch (``ForkServer.alive`` is False and the launcher falls back to ``Popen``).
Forking is safe here: the server never opens a Zenoh session nor imports torch (training
is numba, ``agents.train_kernel``; the server runs its warm-up once before the first FL
client), and its one extra native thread (numba/LLVM) is not needed by the children
(checked: a child compiles a new kernel specialization without it).
"""

from __future__ import annotations

import importlib
import json
import os
import random
import select
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback

import fedgrid.testbed.shells.node  # noqa: F401  what the server preloads: every role's code, numpy, numba, zenoh
from fedgrid.agents import policy, training
from fedgrid.testbed.contracts.names import Phase
from fedgrid.testbed.contracts.scenario import grid_model, load_scenario
from fedgrid.testbed.shells.procutil import die_with_parent, stop

MAX_MESSAGE = 1 << 20  # bytes: an argv and an environment
MAX_FDS = 8
READY_TIMEOUT_S = 60.0  # s: the preload (about 1 s of CPU; 5 s of wall time at load 6 on 2 cores)
REPLY_TIMEOUT_S = 10.0  # s: a fork takes milliseconds
EXIT_REPORT_S = 5.0  # s from a child's end (its pidfd) to the server's report of its status, at most
SERVED = "fedgrid.testbed.shells."


# --- the server ---------------------------------------------------------------------------------

def preload() -> None:
    """Warm the kernels several children share (the imports are this module's)."""
    policy.warm_up()  # 0.65 s of CPU per learned agent otherwise


_trainer_warm = False


def _warm_trainer() -> None:
    """Load numba's cached training kernel (``training.warm_up``) once, before the first FL
    client forks: the nine children then share it."""
    global _trainer_warm
    training.warm_up()
    _trainer_warm = True


def _build_grid_model(argv: list[str]) -> None:
    """Build the grid model of the scenario a role is started with (``--scenario PATH``) once,
    before forking it: the roles share it instead of each solving the power flow and
    reducing the network (46 of them on NPCC took 15 s of a 2-core machine). A scenario that
    does not load is left to the child, which reports it."""
    if "--scenario" not in argv[:-1]:
        return
    path = argv[argv.index("--scenario") + 1]
    if path in _models_built:
        return
    _models_built.add(path)
    try:
        grid_model(load_scenario(path))
    except Exception:  # noqa: BLE001 - the child loads it again and says what is wrong
        pass


_models_built: set[str] = set()


def serve(sock: socket.socket) -> int:
    t0 = time.monotonic()
    preload()
    _send(sock, {"op": "ready", "pid": os.getpid(), "preload_s": round(time.monotonic() - t0, 3),
                 "threads": len(os.listdir("/proc/self/task"))})
    children: dict[int, int] = {}  # pidfd -> pid
    while True:
        ready, _, _ = select.select([sock, *children], [], [])
        for fd in ready:
            if fd is sock:
                try:
                    msg, fds = _recv(sock)
                except (ConnectionError, OSError, ValueError):
                    msg, fds = None, []
                if msg is None:  # the orchestrator closed its end, or is gone
                    return 0
                _spawn(sock, msg, fds, children)
            else:
                pid = children.pop(fd)
                try:
                    _, status = os.waitpid(pid, 0)
                except ChildProcessError:
                    status = signal.SIGKILL
                os.close(fd)
                _send(sock, {"op": "exit", "pid": pid, "status": status})


def _spawn(sock: socket.socket, msg: dict, fds: list[int], children: dict[int, int]) -> None:
    argv, wanted = msg.get("argv") or [], msg.get("fds") or []
    if (msg.get("op") != "spawn" or len(argv) < 3 or argv[1] != "-m" or not str(argv[2]).startswith(SERVED)
            or len(fds) != 1 + len(wanted)):
        for fd in fds:
            os.close(fd)
        _send(sock, {"op": "refused", "what": f"not a served request: {str(argv)[:200]}"})
        return
    if Phase.TRAIN in argv and not _trainer_warm:  # an FL client: nine would load the training kernel
        _warm_trainer()
    _build_grid_model(argv)
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        _child(sock, argv, msg.get("env") or {}, msg.get("cwd") or "/", fds, wanted)  # never returns
    for fd in fds:
        os.close(fd)
    pidfd = os.pidfd_open(pid)
    children[os.dup(pidfd)] = pid
    _send(sock, {"op": "spawned", "pid": pid}, [pidfd])
    os.close(pidfd)


def _child(sock: socket.socket, argv: list[str], env: dict, cwd: str, fds: list[int], wanted: list[int]) -> None:
    """In the forked child: become ``python -m argv[2] argv[3:]``; never returns."""
    code = 1
    try:
        sock.close()
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGCHLD, signal.SIGUSR1, signal.SIGUSR2):
            signal.signal(sig, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)  # what a fresh interpreter has
        os.setsid()
        high = [os.dup2(fd, 200 + i) for i, fd in enumerate(fds)]  # out of the way of the targets
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        os.dup2(high[0], 1)
        os.dup2(high[0], 2)
        for fd, number in zip(high[1:], wanted):
            os.dup2(fd, number)
        keep = {0, 1, 2, *wanted}
        for fd in map(int, os.listdir("/proc/self/fd")):
            if fd not in keep:
                try:
                    os.close(fd)
                except OSError:
                    pass
        os.chdir(cwd)
        os.environ.clear()
        os.environ.update(env)
        sys.stdout = open(1, "w", buffering=1, closefd=False)  # PYTHONUNBUFFERED's line-by-line writes
        sys.stderr = open(2, "w", buffering=1, closefd=False)
        random.seed()  # not the server's state, shared by every child
        sys.argv = [argv[2], *argv[3:]]
        code = importlib.import_module(argv[2]).main(argv[3:]) or 0  # what its ``if __name__ == "__main__"`` does
    except SystemExit as done:
        code = done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
        if isinstance(done.code, str):
            print(done.code, file=sys.stderr)
    except BaseException:
        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the orchestrator decides; it closes the socket
    return serve(socket.socket(fileno=int(args[0])))


# --- the wire -----------------------------------------------------------------------------------

def _send(sock: socket.socket, msg: dict, fds: list[int] = ()) -> None:
    data = json.dumps(msg).encode()
    if fds:
        socket.send_fds(sock, [data], list(fds))
    else:
        sock.send(data)


def _recv(sock: socket.socket) -> tuple[dict | None, list[int]]:
    """One message and its descriptors; (None, []) at the end of the stream."""
    data, fds, _, _ = socket.recv_fds(sock, MAX_MESSAGE, MAX_FDS)
    if not data:
        for fd in fds:
            os.close(fd)
        return None, []
    return json.loads(data), list(fds)


# --- the client ---------------------------------------------------------------------------------

class ForkServerError(RuntimeError):
    pass


class ForkServer:
    """The orchestrator's end: ``launch`` the server, ``wait_ready``, ``spawn`` children, ``close``."""

    def __init__(self, proc: subprocess.Popen, sock: socket.socket):
        self.proc, self.sock, self.ready = proc, sock, None
        self.children: dict[int, ForkedProcess] = {}
        self.pending: dict[int, int] = {}  # pid -> wait status, reported before its spawn reply was read
        self.lock = threading.Lock()
        self.alive = False  # until ready

    @classmethod
    def launch(cls, log_path, env: dict) -> ForkServer:
        """Start the server with its output in ``log_path``; ``wait_ready`` before spawning."""
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        with open(log_path, "ab") as log:
            proc = subprocess.Popen([sys.executable, "-m", "fedgrid.testbed.shells.forkserver", str(theirs.fileno())],
                                    stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                    start_new_session=True, env=env, pass_fds=(theirs.fileno(),))
        theirs.close()
        return cls(proc, mine)

    def wait_ready(self, timeout: float = READY_TIMEOUT_S) -> dict:
        """Wait until the server has preloaded: its ``ready`` message. Raises ForkServerError
        (and closes it) if it does not come within ``timeout`` s."""
        try:
            if not select.select([self.sock], [], [], timeout)[0]:
                raise ForkServerError(f"the fork server did not get ready within {timeout:.0f} s")
            ready, _ = _recv(self.sock)
            if ready is None or ready.get("op") != "ready":
                raise ForkServerError("the fork server exited while preloading")
        except BaseException:
            self.close()
            raise
        self.ready, self.alive = ready, True
        return ready

    @property
    def pid(self) -> int:
        return self.proc.pid

    def spawn(self, argv: list[str], log_fd: int, env: dict, cwd: str | None = None,
              pass_fds: tuple[int, ...] = ()) -> ForkedProcess:
        """Fork ``argv`` (``[python, -m, fedgrid.testbed.shells.X, ...]``); raises
        ForkServerError if the server is gone or refuses (the caller starts it from scratch)."""
        with self.lock:
            if not self.alive:
                raise ForkServerError("the fork server is gone")
            try:
                _send(self.sock, {"op": "spawn", "argv": list(argv), "env": dict(env), "cwd": cwd or os.getcwd(),
                                  "fds": list(pass_fds)}, [log_fd, *pass_fds])
                end = time.monotonic() + REPLY_TIMEOUT_S
                while True:
                    msg, fds = self._next(end - time.monotonic())
                    if msg["op"] == "spawned":
                        child = ForkedProcess(self, list(argv), msg["pid"], fds[0])
                        self.children[child.pid] = child
                        self._deliver()
                        return child
                    if msg["op"] == "refused":
                        raise ForkServerError(msg["what"])
            except (OSError, ValueError, KeyError, IndexError) as exc:
                self.alive = False
                raise ForkServerError(f"the fork server is gone ({exc})") from None

    def pump(self, timeout: float = 0.0) -> None:
        """Read what the server said (exits), waiting at most ``timeout`` s for the first message."""
        with self.lock:
            if not self.alive:
                return
            try:
                self._next(timeout, until_spawned=False)
            except (OSError, ValueError, KeyError):
                self.alive = False

    def _next(self, timeout: float, until_spawned: bool = True):
        """Messages until a spawn reply (returned; OSError if none comes within ``timeout``
        s) or, with ``until_spawned`` False, until the socket is empty after the first
        message or ``timeout``; exits are recorded on the way."""
        end = time.monotonic() + max(0.0, timeout)
        while True:
            wait = max(0.0, end - time.monotonic())
            if not select.select([self.sock], [], [], wait)[0]:
                if until_spawned:
                    raise OSError("no reply from the fork server")
                return None, []
            msg, fds = _recv(self.sock)
            if msg is None:
                self.alive = False
                raise OSError("the fork server closed its end")
            if msg["op"] == "exit":
                self.pending[msg["pid"]] = msg["status"]
                self._deliver()
                if not until_spawned:
                    end = 0.0  # drain what is there, wait no more
                continue
            if until_spawned:
                return msg, fds
            for fd in fds:
                os.close(fd)

    def _deliver(self) -> None:
        for pid in list(self.pending):
            child = self.children.get(pid)
            if child is not None:
                child._exited(os.waitstatus_to_exitcode(self.pending.pop(pid)))

    def close(self) -> None:
        """Close the socket (the server leaves) and reap the server, bounded."""
        with self.lock:
            self.alive = False
            try:
                self.sock.close()
            except OSError:
                pass
        _stop(self.proc)


def _stop(proc: subprocess.Popen) -> None:
    stop(proc, grace=2.0)


class ForkedProcess:
    """A child of the fork server, with the part of ``subprocess.Popen``'s interface the
    orchestrator uses."""

    def __init__(self, server: ForkServer, args: list[str], pid: int, pidfd: int):
        self.server, self.args, self.pid, self.pidfd = server, args, pid, pidfd
        self.returncode: int | None = None

    def _exited(self, code: int) -> None:
        if self.returncode is None:
            self.returncode = code
            os.close(self.pidfd)

    def _gone(self) -> bool:
        """The kernel says it has ended (its pidfd is readable)."""
        return bool(select.select([self.pidfd], [], [], 0)[0])

    def poll(self) -> int | None:
        if self.returncode is None:
            self.server.pump()
            if self.returncode is None and self._gone():  # ended: the server reaps it at once and says so
                end = time.monotonic() + EXIT_REPORT_S
                while self.returncode is None and self.server.alive and time.monotonic() < end:
                    self.server.pump(timeout=end - time.monotonic())  # (others' exits may come first)
                if self.returncode is None:  # the server is gone: its death signal killed the child
                    self._exited(-signal.SIGKILL)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        end = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            left = None if end is None else end - time.monotonic()
            if left is not None and left <= 0:
                raise subprocess.TimeoutExpired(self.args, timeout)
            select.select([self.pidfd], [], [], 0.1 if left is None else min(0.1, left))
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            try:
                signal.pidfd_send_signal(self.pidfd, sig)
            except ProcessLookupError:
                pass

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


if __name__ == "__main__":
    sys.exit(main())
