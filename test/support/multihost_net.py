"""
Hosts as network namespaces on a bridge of their own, for the multi-host tests.

Each host is a network namespace with one interface ``eth1`` (a veth pair whose other end is
a port of the bridge ``br0`` in a namespace of its own) holding a test-only address of
:data:`SUBNET`; nothing joins them to the root namespace, so no packet of theirs can reach
eth0.  A link is cut at the bridge port (the cable pulled at the switch): the host keeps its
address and its processes still reach each other.  Needs root.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import subprocess
import time
from typing import Dict, List, Optional, Sequence

#: Test-only addresses (hosts .1, .2, ...), /24, on links the harness makes itself.
SUBNET = '10.213.0'
PREFIX_LENGTH = 24
#: Interface of each host namespace, and of the bridge.
HOST_DEV = 'eth1'
BRIDGE_DEV = 'br0'
#: Grace before SIGKILL when stopping a process, [s].
STOP_GRACE_S = 10.0
IP_TIMEOUT_S = 10.0
#: The root namespace's interface that must not carry the tests' traffic.
UPLINK = 'eth0'
#: Where each :class:`Hosts` records the namespaces it makes and the process that made them,
#: so that the next run removes what a killed one (SIGKILL runs no cleanup) left behind.
OWNERS_DIR = Path('/run/mas_sync_ros/netns')


def ip(*args: str) -> str:
    """Run ``ip ARGS``; return stdout; CalledProcessError (with stderr) on failure."""
    return subprocess.run(['ip', *args], check=True, capture_output=True, text=True,
                          timeout=IP_TIMEOUT_S).stdout


def uplink_counters() -> Dict[str, int]:
    """Return eth0's tx/rx packet counters in the root namespace (empty if there is none)."""
    base = Path('/sys/class/net') / UPLINK / 'statistics'
    if not base.is_dir():
        return {}
    return {k: int((base / k).read_text()) for k in ('tx_packets', 'rx_packets')}


def netns_pids(ns: str) -> List[int]:
    """Return the PIDs of every process inside the network namespace ``ns``."""
    try:
        return [int(p) for p in ip('netns', 'pids', ns).split()]
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired):
        return []


def _start_time(pid: int) -> Optional[str]:
    """Return the start time of process ``pid`` (``/proc/PID/stat`` field 22), None if gone."""
    try:
        return (Path('/proc') / str(pid) / 'stat').read_text().rsplit(')', 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _delete(namespaces: Sequence[str]) -> None:
    """Kill every process inside ``namespaces`` (by PID), then delete them."""
    for ns in namespaces:
        for pid in netns_pids(ns):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and any(netns_pids(ns) for ns in namespaces):
        time.sleep(0.1)
    for ns in reversed(namespaces):
        subprocess.run(['ip', 'netns', 'del', ns], capture_output=True, timeout=IP_TIMEOUT_S)


def sweep_stale(owners: Path = OWNERS_DIR) -> List[str]:
    """
    Remove the namespaces, and what runs in them, of test runs whose process is gone.

    A run's record (:meth:`Hosts.create`) names its process by PID and start time, so a PID
    used again by another process is not taken for the run.  Returns the namespaces removed.
    """
    removed: List[str] = []
    for record in sorted(owners.glob('*.json')):
        try:
            owner = json.loads(record.read_text())
        except (OSError, ValueError):
            continue
        if _start_time(owner['pid']) == owner['start']:
            continue  # that run is still going
        listed = {line.split()[0] for line in ip('netns', 'list').splitlines() if line}
        stale = [ns for ns in owner['namespaces'] if ns in listed]
        _delete(stale)
        removed += stale
        record.unlink(missing_ok=True)
    return removed


class Hosts:
    """Namespaces ``<tag>a``, ``<tag>b``, ... on a bridge in ``<tag>br``; remove() deletes all."""

    def __init__(self, tag: str, names: Sequence[str], owners: Path = OWNERS_DIR) -> None:
        self.tag = tag
        self.bridge = f'{tag}br'
        self.names = list(names)
        self.ns = {h: f'{tag}{h}' for h in self.names}
        self.address = {h: f'{SUBNET}.{i + 1}' for i, h in enumerate(self.names)}
        self.port = {h: f'v{tag}{h}'[:15] for h in self.names}
        self.created: List[str] = []
        self.procs: List[subprocess.Popen] = []
        self.owners = owners
        self.record = owners / f'{tag}.json'
        #: Namespaces of killed runs that :meth:`create` removed.
        self.swept: List[str] = []

    def create(self) -> None:
        """Remove what killed runs left; make the namespaces, the bridge, a veth per host."""
        self.swept = sweep_stale(self.owners)
        self.owners.mkdir(parents=True, exist_ok=True)
        self.record.write_text(json.dumps({
            'pid': os.getpid(), 'start': _start_time(os.getpid()),
            'namespaces': [self.bridge, *self.ns.values()]}))
        ip('netns', 'add', self.bridge)
        self.created.append(self.bridge)
        ip('-n', self.bridge, 'link', 'add', BRIDGE_DEV, 'type', 'bridge')
        ip('-n', self.bridge, 'link', 'set', BRIDGE_DEV, 'up')
        for h in self.names:
            ns = self.ns[h]
            ip('netns', 'add', ns)
            self.created.append(ns)
            ip('-n', self.bridge, 'link', 'add', self.port[h], 'type', 'veth', 'peer', 'name',
               HOST_DEV, 'netns', ns)
            ip('-n', self.bridge, 'link', 'set', self.port[h], 'master', BRIDGE_DEV, 'up')
            ip('-n', ns, 'addr', 'add', f'{self.address[h]}/{PREFIX_LENGTH}', 'dev', HOST_DEV)
            ip('-n', ns, 'link', 'set', 'lo', 'up')
            ip('-n', ns, 'link', 'set', HOST_DEV, 'up')

    def peers_of(self, host: str) -> List[str]:
        """Return the other hosts' addresses."""
        return [self.address[h] for h in self.names if h != host]

    def set_link(self, host: str, up: bool) -> None:
        """Cut (``up=False``) or restore the host's link at its bridge port."""
        ip('-n', self.bridge, 'link', 'set', self.port[host], 'up' if up else 'down')

    def counters(self, host: str) -> Dict[str, int]:
        """Return the host's eth1 tx/rx packet counters."""
        out = {}
        for key in ('tx_packets', 'rx_packets'):
            out[key] = int(subprocess.run(
                ['ip', 'netns', 'exec', self.ns[host], 'cat',
                 f'/sys/class/net/{HOST_DEV}/statistics/{key}'], check=True,
                capture_output=True, text=True, timeout=IP_TIMEOUT_S).stdout)
        return out

    def routes(self, host: str) -> str:
        """Return the host's routing table (``ip route``)."""
        return ip('-n', self.ns[host], 'route')

    def links(self, host: str) -> List[str]:
        """Return the names of the host's interfaces."""
        return [line.split()[0].split('@')[0]
                for line in ip('-n', self.ns[host], '-br', 'link').splitlines()]

    def start(self, host: str, argv: Sequence[str], env: Dict[str, str],
              log: Path) -> subprocess.Popen:
        """Start ``argv`` inside the host's namespace, in a session of its own, output to log."""
        log.parent.mkdir(parents=True, exist_ok=True)
        with open(log, 'w') as f:
            proc = subprocess.Popen(['ip', 'netns', 'exec', self.ns[host], *argv], env=env,
                                    stdout=f, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)
        self.procs.append(proc)
        return proc

    @staticmethod
    def stop(proc: subprocess.Popen, sig: int = signal.SIGINT,
             grace: float = STOP_GRACE_S) -> Optional[int]:
        """Signal one started process (its process group), SIGKILL after ``grace``."""
        for s, wait in ((sig, grace), (signal.SIGKILL, 5.0)):
            if proc.poll() is not None:
                break
            try:
                os.killpg(proc.pid, s)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        return proc.poll()

    def pids(self, ns: str) -> List[int]:
        """Return the PIDs of every process inside one of our namespaces."""
        return netns_pids(ns)

    def remove(self) -> None:
        """Stop every process started or left in our namespaces (by PID), delete them all."""
        for proc in self.procs:
            self.stop(proc, signal.SIGTERM, grace=3.0)
        # Anything still inside (a node its spawner left behind) dies with the test.
        _delete(self.created)
        self.created.clear()
        self.record.unlink(missing_ok=True)


#: A DDS round trip between two hosts: ``pong`` echoes ``/mh_ping`` on ``/mh_pong``; ``ping``
#: waits for a match, sends COUNT pings at PERIOD and prints one JSON line of the round-trip
#: times [s].  Reliable, keep-last 10 (the project's sample QoS is reliable too).
PINGPONG = """
import json, sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
role, count, period = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
rclpy.init()
node = Node('mh_' + role)
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
sent, rtts = {}, []
if role == 'pong':
    pub = node.create_publisher(String, '/mh_pong', qos)
    node.create_subscription(String, '/mh_ping', pub.publish, qos)
    while rclpy.ok():
        rclpy.spin_once(node, timeout_sec=0.1)
    sys.exit(0)
pub = node.create_publisher(String, '/mh_ping', qos)
def on_pong(msg):
    t = sent.pop(msg.data, None)
    if t is not None:
        rtts.append(time.monotonic() - t)
sub = node.create_subscription(String, '/mh_pong', on_pong, qos)
start = time.monotonic()
while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
    rclpy.spin_once(node, timeout_sec=0.1)
    if time.monotonic() - start > 60:
        print(json.dumps({'error': 'no match', 'rtt_s': []}), flush=True)
        sys.exit(1)
discovered = time.monotonic() - start
time.sleep(1.0)
for k in range(count):
    sent[str(k)] = time.monotonic()
    pub.publish(String(data=str(k)))
    until = time.monotonic() + period
    while time.monotonic() < until:
        rclpy.spin_once(node, timeout_sec=max(0.0, until - time.monotonic()))
end = time.monotonic() + 2.0
while sent and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
print(json.dumps({'discovery_s': discovered, 'rtt_s': rtts, 'lost': len(sent)}), flush=True)
"""
