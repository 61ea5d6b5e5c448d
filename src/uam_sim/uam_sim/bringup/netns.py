"""A vehicle host and a ground host on one machine: two network namespaces and a veth pair.

The companion computer and the ground station of a drone team, stood in for by two Linux
network namespaces joined by one veth pair (the radio link)::

    vehicle netns (uamv-XXXX)                      ground netns (uamg-XXXX)
    lo + veth uamv-XXXX  10.77.0.1/24 <------> 10.77.0.2/24  veth uamg-XXXX + lo

``GroundLink`` is a context manager: it creates both namespaces, the pair, the addresses
and a multicast route on each end (what a Wi-Fi interface with a default route gives), and
removes everything on exit, even when the body raised; the processes still running in
the namespaces then (which only this object's user can have started there) are killed by
pid first. The link can be rate-limited (``tc qdisc ... tbf`` on both ends), cut and
restored (``ip link set ... down``/``up`` on both ends). ``argv`` and ``env`` give the
command line and the environment of a process on one host: ``ip netns exec`` and the
Jazzy discovery settings (``ROS_AUTOMATIC_DISCOVERY_RANGE``, ``ROS_STATIC_PEERS``, see
docs/deploy.md).

Needs root (``CAP_NET_ADMIN``, ``CAP_SYS_ADMIN``) and iproute2; ``unavailable_reason``
says why it cannot run here (the test's skip reason). No rclpy.
"""

import os
import secrets
import shutil
import signal
import subprocess
import time
from typing import Dict, List, Optional, Sequence

VEHICLE, GROUND = 'vehicle', 'ground'
HOSTS = (VEHICLE, GROUND)
DEFAULT_SUBNET = '10.77.0'          # /24; .1 the vehicle, .2 the ground
MULTICAST_NET = '224.0.0.0/4'
_CMD_TIMEOUT_S = 10.0


class NetnsError(RuntimeError):
    """A namespace, link or traffic-control command failed; the message names it."""


def _run(argv: Sequence[str], check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run(list(argv), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, timeout=_CMD_TIMEOUT_S, check=False)
    if check and proc.returncode != 0:
        raise NetnsError(f'{" ".join(argv)}: exit {proc.returncode}: '
                         f'{proc.stderr.decode(errors="replace").strip()}')
    return proc


def unavailable_reason() -> Optional[str]:
    """Return why two namespaces cannot be made here (None when they can).

    Tries it: creates and deletes one throw-away namespace.
    """
    if not hasattr(os, 'geteuid') or not os.path.isdir('/proc/self/ns'):
        return 'network namespaces need Linux'
    if os.geteuid() != 0:
        return 'network namespaces and tc need root (CAP_NET_ADMIN, CAP_SYS_ADMIN)'
    for tool in ('ip', 'tc'):
        if shutil.which(tool) is None:
            return f'iproute2 ({tool}) is not installed'
    name = f'uamchk-{secrets.token_hex(3)}'
    try:
        _run(['ip', 'netns', 'add', name])
    except (NetnsError, OSError, subprocess.TimeoutExpired) as err:
        return f'ip netns add failed: {err}'
    _run(['ip', 'netns', 'del', name], check=False)
    return None


class GroundLink:
    """Two namespaces (vehicle, ground) joined by a veth pair; see the module docstring.

    Args:
        subnet: the first three octets of the pair's /24 (``.1`` vehicle, ``.2`` ground).
        tag: the names' suffix (default: random, so that parallel runs do not clash).
        discovery_range: ``ROS_AUTOMATIC_DISCOVERY_RANGE`` for both hosts.
    """

    def __init__(self, subnet: str = DEFAULT_SUBNET, tag: Optional[str] = None,
                 discovery_range: str = 'LOCALHOST') -> None:
        tag = tag or secrets.token_hex(3)
        self.ns = {VEHICLE: f'uamv-{tag}', GROUND: f'uamg-{tag}'}
        self.dev = dict(self.ns)      # each end is named after its namespace (<= 15 chars)
        self.ip = {VEHICLE: f'{subnet}.1', GROUND: f'{subnet}.2'}
        self.discovery_range = discovery_range
        self.rate: Optional[str] = None
        self.up = False
        self._made: List[str] = []

    # ------------------------------------------------------------------ set-up
    def __enter__(self) -> 'GroundLink':
        try:
            self.setup()
        except BaseException:
            self.teardown()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.teardown()

    def _ns(self, host: str, *argv: str, check: bool = True) -> subprocess.CompletedProcess:
        return _run(['ip', 'netns', 'exec', self.ns[host], *argv], check=check)

    def setup(self) -> None:
        """Create the namespaces, the pair, the addresses and the multicast routes.

        Raises:
            NetnsError: when a command fails (what was made is left for ``teardown``).
        """
        for host in HOSTS:
            _run(['ip', 'netns', 'add', self.ns[host]])
            self._made.append(self.ns[host])
        _run(['ip', 'link', 'add', self.dev[VEHICLE], 'netns', self.ns[VEHICLE], 'type', 'veth',
              'peer', 'name', self.dev[GROUND], 'netns', self.ns[GROUND]])
        for host in HOSTS:
            dev = self.dev[host]
            self._ns(host, 'ip', 'link', 'set', 'lo', 'up')
            self._ns(host, 'ip', 'addr', 'add', f'{self.ip[host]}/24', 'dev', dev)
            self._ns(host, 'ip', 'link', 'set', dev, 'multicast', 'on', 'up')
            self._ns(host, 'ip', 'route', 'add', MULTICAST_NET, 'dev', dev)
        self.up = True

    def teardown(self) -> None:
        """Kill what still runs in the namespaces (by pid), then delete them (and the pair)."""
        for name in list(self._made):
            for pid in self.pids(name):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + 5.0
            while self.pids(name) and time.monotonic() < deadline:
                time.sleep(0.05)
            _run(['ip', 'netns', 'del', name], check=False)
            self._made.remove(name)
        self.up = False

    @staticmethod
    def pids(name: str) -> List[int]:
        """Return the pids of the processes in namespace ``name`` (empty when it is gone)."""
        proc = _run(['ip', 'netns', 'pids', name], check=False)
        if proc.returncode != 0:
            return []
        return [int(p) for p in proc.stdout.split() if p.strip().isdigit()]

    # ------------------------------------------------------------------ processes
    def argv(self, host: str, argv: Sequence[str]) -> List[str]:
        """Return ``argv`` run on ``host`` (``ip netns exec <ns> ...``; it execs, same pid)."""
        return ['ip', 'netns', 'exec', self.ns[host], *argv]

    def peer(self, host: str) -> str:
        """Return the address of the other host."""
        return self.ip[GROUND if host == VEHICLE else VEHICLE]

    def env(self, host: str, base: Optional[Dict[str, str]] = None) -> Dict[str, str]:
        """Return ``base`` (default: this process's) with the discovery settings of ``host``.

        ``ROS_AUTOMATIC_DISCOVERY_RANGE`` (default LOCALHOST: the host's own nodes find
        each other without multicast on the radio) and ``ROS_STATIC_PEERS`` = the other
        host's address (unicast discovery across the link). ``ROS_LOCALHOST_ONLY``, the
        deprecated setting, is removed: it would override both.
        """
        env = dict(os.environ if base is None else base)
        env.pop('ROS_LOCALHOST_ONLY', None)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = self.discovery_range
        env['ROS_STATIC_PEERS'] = self.peer(host)
        return env

    # ------------------------------------------------------------------ the link
    def limit(self, rate: str = '2mbit', burst: str = '32kbit', latency: str = '50ms') -> None:
        """Rate-limit both ends (``tc qdisc replace dev <veth> root tbf ...``)."""
        for host in HOSTS:
            self._ns(host, 'tc', 'qdisc', 'replace', 'dev', self.dev[host], 'root', 'tbf',
                     'rate', rate, 'burst', burst, 'latency', latency)
        self.rate = rate

    def unlimit(self) -> None:
        """Remove the rate limit of both ends."""
        for host in HOSTS:
            self._ns(host, 'tc', 'qdisc', 'del', 'dev', self.dev[host], 'root', check=False)
        self.rate = None

    def cut(self) -> None:
        """Take both ends down (``ip link set <veth> down``): nothing crosses the link."""
        for host in HOSTS:
            self._ns(host, 'ip', 'link', 'set', self.dev[host], 'down')
        self.up = False

    def restore(self) -> None:
        """Bring both ends up again, with their multicast routes (down drops them)."""
        for host in HOSTS:
            self._ns(host, 'ip', 'link', 'set', self.dev[host], 'up')
            self._ns(host, 'ip', 'route', 'replace', MULTICAST_NET, 'dev', self.dev[host])
        self.up = True

    def counters(self, host: str) -> Dict[str, int]:
        """Return the tx/rx bytes and packets and tx drops of ``host``'s end."""
        base = f'/sys/class/net/{self.dev[host]}/statistics'
        out = {}
        for key in ('tx_bytes', 'rx_bytes', 'tx_packets', 'rx_packets', 'tx_dropped'):
            proc = self._ns(host, 'cat', f'{base}/{key}', check=False)
            text = proc.stdout.decode().strip()
            out[key] = int(text) if text.isdigit() else -1
        return out
