"""Start and stop an ArduCopter SITL binary, reachable only from this machine.

ArduPilot SITL has no bind-address option: by default it listens on 0.0.0.0 (TCP 5760, 5762,
5763 for SERIAL0-2) and always binds its simulated RC input on UDP 0.0.0.0:5501
(``AP_RCProtocol_UDP::init``, started whatever RC_PROTOCOLS says). This module closes all of
it off:

* ``isolation="netns"`` (the default where ``unshare --net`` works, e.g. as root): SITL runs in
  a private network namespace holding nothing but a loopback interface, so no socket it opens
  (RC 5501 included) can be reached from this machine or any other. MAVLink leaves the
  namespace through a pseudo-terminal (``--serial0 uart:/dev/pts/N``); a relay thread in this
  process copies it to a UDP socket on 127.0.0.1 (``connection_string``, ``udpin:127.0.0.1:P``).
* ``isolation="loopback"`` (fallback): SERIAL0 is a UDP client of 127.0.0.1:P
  (``--serial0 udpclient:127.0.0.1:P``). The RC input socket still binds 0.0.0.0:5501+10*I
  there: :func:`exposed_sockets` reports it and :class:`SitlProcess` warns.

In both modes SERIAL1, SERIAL2 and SERIAL5-8 are ``none:`` (no TCP listeners); SERIAL3/4 stay
the simulated GPS1/GPS2. The built-in hexa physics opens no other socket (the JSON/Gazebo
ports 9002/9003 belong to other ``--model`` values, the FlightGear view needs ``-F``, the CAN
multicast needs CAN_Px_DRIVER).

Cleanup: the binary runs in its own process group (``start_new_session``), gets SIGKILL if this
process dies (``PR_SET_PDEATHSIG``, so even ``kill -9`` of the run leaves no orphan), and
:meth:`SitlProcess.stop` runs from the context manager, from ``atexit`` and on Ctrl-C
(KeyboardInterrupt unwinds through the context manager). Each run has its own scratch
directory (the binary's cwd: eeprom.bin, logs/, terrain/), removed on stop.
"""

from __future__ import annotations

import atexit
import collections
import contextlib
import ctypes
import errno
import logging
import os
import re
import select
import shutil
import signal
import socket
import subprocess
import tempfile
import termios
import threading
import time
import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

_LOG = logging.getLogger(__name__)

ENV_BINARY = "VISAFE_ARDUCOPTER"
"""Environment variable naming the ArduCopter SITL binary (``--sitl-bin`` overrides it)."""

DEFAULT_PARAM_FILES = ("copter.parm", "copter-hexa.parm")
"""ArduPilot's default copter and hexa parameter files (Tools/autotest/default_params/)."""

BASE_MAVLINK_PORT = 14550
"""Loopback UDP port of instance 0's MAVLink link; instance I uses 14550 + 10 * I."""

ISOLATIONS = ("auto", "netns", "loopback")


class SitlConfigError(ValueError):
    """Bad SITL configuration (binary, parameter directory, instance, speed-up, ...)."""


class SitlProcessError(RuntimeError):
    """The SITL process failed to start, exited, or did not become ready."""


@dataclass(frozen=True)
class SitlHome:
    """SITL start location (``--home lat,lon,alt,yaw``).

    Attributes:
        lat_deg: geodetic latitude, deg.
        lon_deg: geodetic longitude, deg.
        alt_m: altitude above mean sea level of the ground at home, m.
        yaw_deg: initial heading, deg from North towards East.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float
    yaw_deg: float = 0.0

    def as_arg(self) -> str:
        """Return the ``--home`` argument string."""
        return f"{self.lat_deg:.9f},{self.lon_deg:.9f},{self.alt_m:.3f},{self.yaw_deg:.2f}"


@dataclass(frozen=True)
class SitlConfig:
    """Everything needed to start one ArduCopter SITL.

    Attributes:
        binary: path of the ``arducopter`` SITL executable.
        param_files: parameter files passed to ``--defaults`` in order (later ones win).
        home: start location.
        instance: SITL instance number ``-I`` (0..99); its ports move by 10 per instance.
        speedup: ``--speedup`` (simulation time / wall time), > 0.
        isolation: "auto", "netns" or "loopback" (see the module docstring).
        mavlink_port: loopback UDP port of the MAVLink link; default 14550 + 10 * instance.
        scratch_root: parent of the per-run scratch directory (default: the system temp dir).
        keep_scratch: keep the scratch directory after stop (for debugging).
        ready_timeout_s: wall-clock limit for the binary to open its MAVLink port, s.
    """

    binary: Path
    param_files: tuple[Path, ...]
    home: SitlHome
    instance: int = 0
    speedup: float = 1.0
    isolation: str = "auto"
    mavlink_port: int | None = None
    scratch_root: Path | None = None
    keep_scratch: bool = False
    ready_timeout_s: float = 30.0

    def __post_init__(self) -> None:
        if not 0 <= self.instance <= 99:
            raise SitlConfigError(f"instance: {self.instance} is out of range; allowed 0..99")
        if not self.speedup > 0.0:
            raise SitlConfigError(f"speedup: {self.speedup} must be > 0")
        if self.isolation not in ISOLATIONS:
            raise SitlConfigError(
                f"isolation: {self.isolation!r} is not one of {', '.join(ISOLATIONS)}"
            )
        if self.mavlink_port is not None and not 1024 <= self.mavlink_port <= 65535:
            raise SitlConfigError(f"mavlink_port: {self.mavlink_port} not in 1024..65535")

    @property
    def port(self) -> int:
        """The loopback UDP port the adapter listens on for this instance's MAVLink."""
        if self.mavlink_port is not None:
            return self.mavlink_port
        return BASE_MAVLINK_PORT + 10 * self.instance


def resolve_binary(path: str | os.PathLike[str] | None,
                   environ: Mapping[str, str] | None = None) -> Path:
    """Return the SITL binary from ``--sitl-bin PATH`` or else ``$VISAFE_ARDUCOPTER``.

    Raises:
        SitlConfigError: neither is given, the file does not exist, or it is not executable.
    """
    env = os.environ if environ is None else environ
    source = "--sitl-bin"
    if path is None or str(path) == "":
        path = env.get(ENV_BINARY) or None
        source = ENV_BINARY
    if path is None:
        raise SitlConfigError(
            f"no ArduCopter SITL binary: pass --sitl-bin PATH or set {ENV_BINARY}"
        )
    binary = Path(path).expanduser()
    if not binary.is_file():
        raise SitlConfigError(f"{source}: {binary} does not exist or is not a file")
    if not os.access(binary, os.X_OK):
        raise SitlConfigError(f"{source}: {binary} is not executable")
    return binary.resolve()


def _source_tree_candidates(binary: Path) -> list[Path]:
    """Directories that may be the ArduPilot source root of a binary (ancestors, waf cache)."""
    candidates: list[Path] = []
    for start in (binary, binary.resolve()):
        candidates.extend(start.parents)
        for ancestor in start.parents:
            cache = ancestor / "c4che" / "sitl_cache.py"
            if cache.is_file():  # an out-of-tree waf build: the cache names the source root
                text = cache.read_text(errors="replace")
                candidates.extend(Path(m) for m in re.findall(r"'([^']*)/wscript'", text))
    return candidates


def find_default_params(binary: Path, params_dir: str | os.PathLike[str] | None = None,
                        names: Sequence[str] = DEFAULT_PARAM_FILES) -> tuple[Path, ...]:
    """ArduPilot's default copter + hexa parameter files.

    Args:
        binary: the SITL binary (its source tree is searched when params_dir is None).
        params_dir: a directory holding the files (``--sitl-params DIR``).
        names: file names to find, in ``--defaults`` order.

    Raises:
        SitlConfigError: the files cannot be found.
    """
    if params_dir is not None:
        directory = Path(params_dir).expanduser()
        missing = [n for n in names if not (directory / n).is_file()]
        if missing:
            raise SitlConfigError(f"--sitl-params: {directory} lacks {', '.join(missing)}")
        return tuple(directory / n for n in names)
    for root in _source_tree_candidates(binary):
        directory = root / "Tools" / "autotest" / "default_params"
        if all((directory / n).is_file() for n in names):
            return tuple(directory / n for n in names)
    raise SitlConfigError(
        f"cannot find {', '.join(names)} beside {binary} (Tools/autotest/default_params/ of "
        f"its source tree); pass --sitl-params DIR"
    )


_NETNS_OK: dict[str, bool] = {}


def _unshare_prefix() -> list[str] | None:
    """Return the command prefix that runs a program in a fresh network namespace, or None."""
    exe = shutil.which("unshare")
    if exe is None:
        return None
    prefixes = [[exe, "--net", "--"]]
    if os.geteuid() != 0:
        prefixes = [[exe, "--user", "--map-root-user", "--net", "--"]]
    for prefix in prefixes:
        key = " ".join(prefix)
        if key not in _NETNS_OK:
            try:
                result = subprocess.run([*prefix, "true"], capture_output=True, timeout=10)
                _NETNS_OK[key] = result.returncode == 0
            except (OSError, subprocess.TimeoutExpired):
                _NETNS_OK[key] = False
        if _NETNS_OK[key]:
            return prefix
    return None


def netns_available() -> bool:
    """Whether SITL can be started in a private network namespace here."""
    return _unshare_prefix() is not None


def _set_pdeathsig() -> None:
    """In the child before exec: die with SIGKILL when the parent dies (Linux prctl)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except OSError:
        pass


# --------------------------------------------------------------------------- sockets


@dataclass(frozen=True)
class SocketInfo:
    """One inet socket of a process (from /proc/<pid>/net/*).

    Attributes:
        proto: "tcp", "tcp6", "udp" or "udp6".
        local_ip: local address (dotted quad or IPv6 text).
        local_port: local port.
        remote_ip: remote address ("0.0.0.0"/"::" when unconnected).
        remote_port: remote port (0 when unconnected).
        state: kernel state code (hex text: "0A" LISTEN, "01" ESTABLISHED, "07" UDP unconnected).
        inode: socket inode.
    """

    proto: str
    local_ip: str
    local_port: int
    remote_ip: str
    remote_port: int
    state: str
    inode: int

    @property
    def listening(self) -> bool:
        """True for a TCP listener or an unconnected UDP socket (accepts anyone)."""
        if self.proto.startswith("tcp"):
            return self.state == "0A"
        return self.remote_port == 0

    @property
    def loopback_only(self) -> bool:
        """True if only this machine can reach it (bound to, or connected only to, loopback)."""
        if _is_loopback(self.local_ip):
            return True
        return not self.listening and _is_loopback(self.remote_ip)


def _is_loopback(ip: str) -> bool:
    return ip.startswith("127.") or ip in ("::1", "::ffff:127.0.0.1") or ip.startswith(
        "::ffff:127.")


def _decode_addr(text: str, v6: bool) -> tuple[str, int]:
    addr, port = text.split(":")
    raw = bytes.fromhex(addr)
    if v6:
        # /proc prints the IPv6 address as four host-order 32-bit words
        raw = b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4))
        return socket.inet_ntop(socket.AF_INET6, raw), int(port, 16)
    return socket.inet_ntop(socket.AF_INET, raw[::-1]), int(port, 16)


def socket_inodes(pid: int) -> set[int]:
    """Inodes of the sockets among a process's open file descriptors."""
    inodes: set[int] = set()
    fd_dir = Path(f"/proc/{pid}/fd")
    for fd in fd_dir.iterdir():
        with contextlib.suppress(OSError):
            target = os.readlink(fd)
            if target.startswith("socket:["):
                inodes.add(int(target[8:-1]))
    return inodes


def list_sockets(pid: int) -> list[SocketInfo]:
    """List the inet sockets (TCP/UDP, v4/v6) a running process holds, in its network namespace."""
    inodes = socket_inodes(pid)
    found: list[SocketInfo] = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        table = Path(f"/proc/{pid}/net/{proto}")
        if not table.exists():
            continue
        for line in table.read_text().splitlines()[1:]:
            cols = line.split()
            if len(cols) < 10:
                continue
            inode = int(cols[9])
            if inode not in inodes:
                continue
            v6 = proto.endswith("6")
            lip, lport = _decode_addr(cols[1], v6)
            rip, rport = _decode_addr(cols[2], v6)
            found.append(SocketInfo(proto, lip, lport, rip, rport, cols[3], inode))
    return found


def net_namespace(pid: int) -> str:
    """Return the network namespace id of a process (``net:[inode]``)."""
    return os.readlink(f"/proc/{pid}/ns/net")


def net_interfaces(pid: int) -> list[str]:
    """Network interfaces visible in a process's namespace (from /proc/<pid>/net/dev)."""
    lines = Path(f"/proc/{pid}/net/dev").read_text().splitlines()[2:]
    return [line.split(":")[0].strip() for line in lines if ":" in line]


def exposed_sockets(pid: int) -> list[SocketInfo]:
    """Sockets of a process that something other than this machine could reach.

    A process in its own network namespace with no interface but ``lo`` exposes nothing;
    otherwise every socket that is neither bound to loopback nor connected to loopback counts.
    """
    if net_namespace(pid) != net_namespace(os.getpid()) and set(net_interfaces(pid)) <= {"lo"}:
        return []
    return [s for s in list_sockets(pid) if not s.loopback_only]


# --------------------------------------------------------------------------- the process


_LIVE: weakref.WeakSet[SitlProcess] = weakref.WeakSet()


def _stop_all_at_exit() -> None:
    for proc in list(_LIVE):
        with contextlib.suppress(Exception):
            proc.stop()


atexit.register(_stop_all_at_exit)


def make_raw(fd: int) -> None:
    """Put a tty in raw mode as cfmakeraw(3) does, so that every byte passes unchanged.

    Cleared: input translation and flow control (IGNBRK BRKINT PARMRK ISTRIP INLCR IGNCR ICRNL
    IXON IXOFF IXANY INPCK IMAXBEL: CR/LF rewriting, 0x11/0x13 eaten as XON/XOFF), output
    processing (OPOST: LF -> CR LF), echo, canonical lines and signal characters (ECHO ECHONL
    ICANON ISIG IEXTEN: 0x03 as SIGINT, 0x7f as erase); 8 data bits, no parity; reads return as
    soon as one byte is there (VMIN 1, VTIME 0). Python's ``tty.setraw`` leaves INLCR, IGNCR,
    PARMRK, IXOFF and IXANY as they were.
    """
    attrs = termios.tcgetattr(fd)
    iflag, oflag, cflag, lflag = attrs[0], attrs[1], attrs[2], attrs[3]
    iflag &= ~(termios.IGNBRK | termios.BRKINT | termios.PARMRK | termios.ISTRIP
               | termios.INLCR | termios.IGNCR | termios.ICRNL | termios.IXON | termios.IXOFF
               | termios.IXANY | termios.INPCK | getattr(termios, "IMAXBEL", 0))
    oflag &= ~termios.OPOST
    lflag &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN)
    cflag &= ~(termios.CSIZE | termios.PARENB)
    cflag |= termios.CS8 | termios.CREAD
    cc = list(attrs[6])
    cc[termios.VMIN] = 1
    cc[termios.VTIME] = 0
    termios.tcsetattr(fd, termios.TCSANOW, [iflag, oflag, cflag, lflag, attrs[4], attrs[5], cc])


def is_raw(fd: int) -> bool:
    """Whether a tty passes bytes unchanged (see :func:`make_raw`)."""
    iflag, oflag, _cflag, lflag = termios.tcgetattr(fd)[:4]
    return not (iflag & (termios.INLCR | termios.IGNCR | termios.ICRNL | termios.IXON
                         | termios.IXOFF | termios.ISTRIP | termios.PARMRK)
                or oflag & termios.OPOST
                or lflag & (termios.ECHO | termios.ICANON | termios.ISIG | termios.IEXTEN))


class _PtyRelay:
    """Copies bytes between a pty master and a loopback UDP peer (netns MAVLink bridge).

    Nothing is lost or changed on the way, however the two ends are scheduled:

    * autopilot -> adapter: everything readable on the master is read (up to
      ``MAX_DATAGRAM`` bytes) and sent as one datagram, so a burst (the parameter list) goes
      in a few large datagrams, not thousands of small ones whose kernel overhead fills the
      receiver's buffer. MAVLink packets may straddle datagrams: the adapter's parser reads
      the link as a byte stream. A full socket buffer is waited on, never dropped; bytes
      sent before the adapter's socket exists (connection refused) are counted in
      ``bytes_unheard`` (the boot chatter before anyone listens);
    * adapter -> autopilot: datagrams are queued and written to the master as the pty takes
      them (partial writes and EAGAIN resumed, never dropped); only a backlog beyond
      ``MAX_BACKLOG`` bytes, an autopilot not reading at all, drops (counted).

    The caller makes the slave raw (:func:`make_raw`): a cooked line discipline would turn CR
    into LF, eat XON/XOFF and signal characters and echo the adapter's bytes back.

    Attributes:
        bytes_out: bytes autopilot -> adapter sent.
        bytes_in: bytes adapter -> autopilot written to the pty.
        datagrams_out: datagrams sent to the adapter.
        bytes_unheard: autopilot bytes sent while the adapter's port was closed.
        bytes_dropped: bytes lost otherwise (either direction; see above), 0 on a healthy link.
    """

    MAX_DATAGRAM = 32768
    """Largest datagram sent to the adapter, bytes (loopback carries up to 65507)."""
    MAX_BACKLOG = 1 << 20
    """Bytes adapter -> autopilot held while the pty is full before dropping, bytes."""

    def __init__(self, master_fd: int, port: int) -> None:
        self._master = master_fd
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with contextlib.suppress(OSError):
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        with contextlib.suppress(OSError):
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 22)
        self._sock.bind(("127.0.0.1", 0))
        self._sock.connect(("127.0.0.1", port))
        self._sock.setblocking(False)
        os.set_blocking(master_fd, False)
        with contextlib.suppress(termios.error):
            make_raw(master_fd)  # a pty master is raw already; the slave is the caller's
        self._stop = threading.Event()
        self._pty_lock = threading.Lock()  # _to_pty, bytes_in and writes to the master
        self._to_pty = bytearray()
        self._to_sock = bytearray()
        self.bytes_out = 0  # autopilot -> adapter
        self.bytes_in = 0  # adapter -> autopilot
        self.datagrams_out = 0
        self.bytes_unheard = 0
        self.bytes_dropped = 0
        self._thread = threading.Thread(target=self._run, name="sitl-pty-relay", daemon=True)
        self._thread.start()

    def _read_master(self) -> bool:
        """Read what the master has (up to MAX_DATAGRAM buffered); False once it is gone."""
        while len(self._to_sock) < self.MAX_DATAGRAM:
            try:
                data = os.read(self._master, self.MAX_DATAGRAM - len(self._to_sock))
            except BlockingIOError:
                return True
            except OSError:  # EIO: the autopilot closed its end (exited)
                return False
            if not data:
                return False
            self._to_sock += data
        return True

    def _send_sock(self) -> None:
        """Send the buffered autopilot bytes as datagrams (stops when the socket is full)."""
        while self._to_sock:
            chunk = bytes(self._to_sock[:self.MAX_DATAGRAM])
            try:
                self._sock.send(chunk)
            except BlockingIOError:
                return  # socket buffer full: wait until writable, keep the bytes
            except ConnectionRefusedError:
                # the adapter is not listening (yet): nobody hears what the autopilot says
                self.bytes_unheard += len(chunk)
            except OSError:
                self.bytes_dropped += len(chunk)
            else:
                self.bytes_out += len(chunk)
                self.datagrams_out += 1
            del self._to_sock[:len(chunk)]

    def _read_sock(self) -> None:
        while True:
            try:
                data = self._sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. a refusal reported for an earlier send: nothing to read
                return
            with self._pty_lock:
                if len(self._to_pty) + len(data) > self.MAX_BACKLOG:
                    self.bytes_dropped += len(data)  # the autopilot reads nothing at all
                    continue
                self._to_pty += data

    def _write_master(self) -> bool:
        """Write queued adapter bytes to the pty (as much as it takes); False once it is gone."""
        with self._pty_lock:
            while self._to_pty:
                try:
                    n = os.write(self._master, self._to_pty)
                except BlockingIOError:
                    return True
                except OSError:
                    return False
                if n <= 0:
                    return True
                self.bytes_in += n
                del self._to_pty[:n]
        return True

    def write_direct(self, data: bytes) -> None:
        """Write adapter bytes to the pty from the caller's thread, in order with the relayed ones.

        The lockstep SITL's deliveries (:mod:`sitl.lockstep.ownship`): one system call instead
        of DroneKit's writer thread, a loopback datagram and this relay's thread. What the pty
        does not take at once (or what would overtake bytes still queued) is queued for the
        relay's thread, which writes it when the pty is writable (within its 0.1 s select).
        Counted in ``bytes_in`` as written.
        """
        with self._pty_lock:
            if not self._to_pty:
                try:
                    n = max(os.write(self._master, data), 0)
                except BlockingIOError:
                    n = 0
                except OSError:  # the autopilot is gone: as a relayed write, nothing to do
                    return
                self.bytes_in += n
                data = data[n:]
            if data:
                self._to_pty += data

    def _run(self) -> None:
        alive = True
        while alive and not self._stop.is_set():
            wanted_w = []
            if self._to_pty:
                wanted_w.append(self._master)
            if self._to_sock:
                wanted_w.append(self._sock)
            wanted_r = [self._sock]
            if len(self._to_sock) < self.MAX_DATAGRAM:
                wanted_r.append(self._master)
            try:
                readable, writable, _ = select.select(wanted_r, wanted_w, [], 0.1)
            except (OSError, ValueError):
                return
            if self._master in readable:
                alive = self._read_master()
            if self._to_sock:
                self._send_sock()
            if self._sock in readable:
                self._read_sock()
            if self._to_pty:
                alive = self._write_master() and alive
        if self._to_sock:  # the autopilot's last words
            self._send_sock()

    @property
    def local_port(self) -> int:
        """The relay's own loopback port (what the adapter sees as the autopilot's address)."""
        return int(self._sock.getsockname()[1])

    def stats(self) -> dict[str, int]:
        """The counters (bytes; see the class docstring), keys prefixed ``relay_``."""
        return {"relay_bytes_out": self.bytes_out, "relay_bytes_in": self.bytes_in,
                "relay_datagrams_out": self.datagrams_out,
                "relay_bytes_unheard": self.bytes_unheard,
                "relay_bytes_dropped": self.bytes_dropped}

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._sock.close()


@dataclass
class _Output:
    """The SITL's console output (bounded), collected by a reader thread."""

    lines: collections.deque[str] = field(default_factory=lambda: collections.deque(maxlen=400))
    cond: threading.Condition = field(default_factory=threading.Condition)
    closed: bool = False


class SitlProcess:
    """One running ArduCopter SITL (context manager; :meth:`stop` is idempotent).

    Example::

        with SitlProcess(config) as sitl:
            vehicle = dronekit.connect(sitl.connection_string, ...)
    """

    READY_PATTERNS = (re.compile(r"UDP connection 127\.0\.0\.1"), re.compile(r"Opened /dev/"))

    def __init__(self, config: SitlConfig) -> None:
        self.config = config
        self.isolation = self._choose_isolation(config.isolation)
        self.scratch_dir: Path | None = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._pgid: int | None = None
        self._relay: _PtyRelay | None = None
        self._pty_fds: tuple[int, int] | None = None
        self._reader: threading.Thread | None = None
        self._output = _Output()
        self._lock = threading.Lock()
        self._stopped = False

    @staticmethod
    def _choose_isolation(requested: str) -> str:
        if requested == "loopback":
            return "loopback"
        if netns_available():
            return "netns"
        if requested == "netns":
            raise SitlConfigError(
                "isolation: 'netns' needs `unshare --net` (root or user namespaces); use "
                "'loopback' or 'auto'"
            )
        return "loopback"

    # -- life cycle

    def __enter__(self) -> SitlProcess:
        if self._proc is None:  # `with SitlProcess(cfg)` or `with started_process`
            self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def command(self, serial0: str) -> list[str]:
        """Return the command line that starts the binary (without the namespace prefix)."""
        cfg = self.config
        cmd = [
            str(cfg.binary),
            "--model", "hexa",
            "--speedup", f"{cfg.speedup:g}",
            "-I", str(cfg.instance),
            "--home", cfg.home.as_arg(),
            "--defaults", ",".join(str(p) for p in cfg.param_files),
            "--serial0", serial0,
        ]
        for idx in (1, 2, 5, 6, 7, 8):  # no TCP listeners; 3 and 4 stay the simulated GPSs
            cmd += [f"--serial{idx}", "none:"]
        return cmd

    def start(self) -> None:
        """Start the binary and wait until it has opened its MAVLink port.

        Raises:
            SitlProcessError: it exited or did not get ready in ``ready_timeout_s``.
        """
        if self._proc is not None:
            raise SitlProcessError("this SitlProcess was already started")
        cfg = self.config
        for path in (cfg.binary, *cfg.param_files):
            if not Path(path).is_file():
                raise SitlConfigError(f"SITL file {path} does not exist")
        self.scratch_dir = Path(tempfile.mkdtemp(prefix=f"visafe-sitl-I{cfg.instance}-",
                                                 dir=cfg.scratch_root))
        prefix: list[str] = []
        if self.isolation == "netns":
            master, slave = os.openpty()
            make_raw(slave)
            self._pty_fds = (master, slave)
            serial0 = f"uart:{os.ttyname(slave)}:921600"
            prefix = _unshare_prefix() or []
            self._relay = _PtyRelay(master, cfg.port)
        else:
            serial0 = f"udpclient:127.0.0.1:{cfg.port}"
        cmd = prefix + self.command(serial0)
        _LOG.info("starting SITL (%s): %s", self.isolation, " ".join(cmd))
        try:
            self._proc = subprocess.Popen(
                cmd, cwd=self.scratch_dir, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT, start_new_session=True, preexec_fn=_set_pdeathsig,
                close_fds=True,
            )
        except OSError as err:
            self.stop()
            raise SitlProcessError(f"cannot start {cfg.binary}: {err}") from err
        self._pgid = self._proc.pid  # start_new_session: pgid == pid
        _LIVE.add(self)
        self._reader = threading.Thread(target=self._read_output, name="sitl-output",
                                        daemon=True)
        self._reader.start()
        try:
            self.spawned(self._proc.pid)
            self._wait_ready(cfg.ready_timeout_s)
        except BaseException:
            self.stop()
            raise

    def spawned(self, pid: int) -> None:
        """Hook called as soon as the binary runs, before the wait for its MAVLink port.

        Nothing by default; the lockstep SITL binds its physics socket here (SITL's start-up
        already waits on physics frames). An exception stops the process.
        """

    def _read_output(self) -> None:
        assert self._proc is not None and self._proc.stdout is not None
        log_path = self.scratch_dir / "sitl-console.log" if self.scratch_dir else None
        with contextlib.ExitStack() as stack:
            log = stack.enter_context(open(log_path, "w")) if log_path else None  # noqa: SIM115
            # stop() closes the pipe under this thread: reading then raises, which ends it
            with contextlib.suppress(OSError, ValueError):
                for raw in self._proc.stdout:
                    line = raw.decode(errors="replace").rstrip("\r\n")
                    if log is not None:
                        with contextlib.suppress(OSError, ValueError):
                            log.write(line + "\n")
                    with self._output.cond:
                        self._output.lines.append(line)
                        self._output.cond.notify_all()
        with self._output.cond:
            self._output.closed = True
            self._output.cond.notify_all()

    def _wait_ready(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        with self._output.cond:
            while True:
                if any(p.search(line) for line in self._output.lines for p in self.READY_PATTERNS):
                    return
                if self._output.closed or (self._proc is not None and
                                           self._proc.poll() is not None):
                    if self._proc is not None:  # stdout closes a moment before the exit
                        with contextlib.suppress(subprocess.TimeoutExpired):
                            self._proc.wait(timeout=2.0)
                    raise SitlProcessError(
                        f"SITL exited during start-up (code {self.returncode}): "
                        + " | ".join(list(self._output.lines)[-5:])
                    )
                left = deadline - time.monotonic()
                if left <= 0:
                    raise SitlProcessError(
                        f"SITL did not open its MAVLink port within {timeout_s:g} s: "
                        + " | ".join(list(self._output.lines)[-5:])
                    )
                self._output.cond.wait(min(left, 0.2))

    def stop(self, grace_s: float = 3.0) -> None:
        """Stop the binary and everything in its process group; remove the scratch dir."""
        with self._lock:
            if self._stopped:
                return
            self._stopped = True
        proc = self._proc
        if proc is not None:
            for sig, wait_s in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 5.0)):
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(self._pgid or proc.pid, sig)
                try:
                    proc.wait(timeout=wait_s)
                    break
                except subprocess.TimeoutExpired:
                    continue
            # anything left in the group (a child that outlived its parent) goes too
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self._pgid or proc.pid, signal.SIGKILL)
            if proc.stdout is not None:
                with contextlib.suppress(OSError):
                    proc.stdout.close()
        if self._reader is not None:
            self._reader.join(timeout=2.0)
        if self._relay is not None:
            self._relay.close()
        if self._pty_fds is not None:
            for fd in self._pty_fds:
                with contextlib.suppress(OSError):
                    os.close(fd)
            self._pty_fds = None
        if self.scratch_dir is not None and not self.config.keep_scratch:
            shutil.rmtree(self.scratch_dir, ignore_errors=True)
        _LIVE.discard(self)

    # -- state

    @property
    def pid(self) -> int | None:
        """Process id of the SITL binary (None before start)."""
        return None if self._proc is None else self._proc.pid

    @property
    def returncode(self) -> int | None:
        """Exit status once it has exited, else None."""
        return None if self._proc is None else self._proc.poll()

    def running(self) -> bool:
        """Return True while the binary runs."""
        return self._proc is not None and self._proc.poll() is None and not self._stopped

    @property
    def connection_string(self) -> str:
        """What the adapter connects to: ``udpin:127.0.0.1:PORT`` (loopback only)."""
        return f"udpin:127.0.0.1:{self.config.port}"

    def output(self) -> list[str]:
        """Return the console lines seen so far (the last 400)."""
        with self._output.cond:
            return list(self._output.lines)

    def banner(self) -> str | None:
        """Return the console's firmware line, e.g. 'ArduCopter V4.7.0-dev (90700977)'."""
        for line in self.output():
            match = re.search(r"(Ardu\w+ V\d[^\s]*(?: \([0-9a-f]+\))?)", line)
            if match:
                return match.group(1)
        return None

    def relay_stats(self) -> dict[str, int]:
        """The pty relay's counters (netns isolation; see :class:`_PtyRelay`), else {}."""
        return self._relay.stats() if self._relay is not None else {}

    def exposed_sockets(self) -> list[SocketInfo]:
        """Sockets of the running binary that something beyond this machine could reach."""
        if self.pid is None or not self.running():
            return []
        try:
            return exposed_sockets(self.pid)
        except OSError as err:
            if err.errno in (errno.ENOENT, errno.ESRCH):
                return []
            raise
