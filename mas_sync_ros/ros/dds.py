"""
Environment for every ROS process the project starts: the network it may use, its own domain.

Fast DDS with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` tries only 32 participant ids, so
runs of more than ~30 processes do not fully discover.  The default profile (measured here:
100 processes discover) disables the builtin transports and uses one UDPv4 transport
whitelisted to 127.0.0.1, with multicast discovery on loopback: no packet leaves the host.

A run split over several hosts (:func:`profile_xml` with ``interface`` and ``peers``) uses
the same transport whitelisted to the one local IPv4 address the user names, and unicast
discovery to the peers the user names (Fast DDS initial peers), plus the host's own address
so that processes on one host find each other; no multicast.  Nothing else is whitelisted,
so no socket binds to, and no packet goes out of, any other interface.

Discovery is ``simple`` (every participant announces itself to every other: multicast on
loopback, or unicast to the peers) or ``server`` (:data:`DISCOVERY_SERVER`): every process is
a Fast DDS discovery *client* of one server participant of the run, which the spawner starts
(:func:`server_profile_xml`) on the same one address at :func:`discovery_server_port`;
announcements then go to the server only (O(n) instead of O(n^2) at start-up).  A tool such
as ``ros2 topic echo`` joins such a run as a *super client* (it sees the whole graph):
:data:`SUPER_CLIENT_PROFILE_FILE` in the run's ``dds`` directory.  This module does not
import rclpy: the spawn script and the tests call it before starting processes, and a node
process calls :func:`middleware_error` before it loads rclpy.

The profile is Fast DDS's: every environment built here names ``rmw_fastrtps_cpp``
(:data:`RMW_IMPLEMENTATION`), whatever the caller's shell has.  Under another middleware the
profile would be ignored, and with it the whitelist that keeps every socket on loopback.
"""

from __future__ import annotations

import ipaddress
import os
from pathlib import Path
from typing import Dict, List, Mapping, Optional, Sequence

# Only what imports no numpy: nodes/__init__.py imports this module before numpy is loaded.
from ..core.codes import DOMAIN_ID_RANGE, LOOPBACK_ADDRESS

#: Participant-port slots each process tries; above the largest process count we run.
MUTATION_TRIES = 400
PROFILE_FILE = 'fastdds_loopback.xml'
#: Participant ids probed at each initial peer (``maxInitialPeersRange``): the unicast
#: discovery announcements go to this many ports of every peer address, so it must exceed
#: the number of ROS processes (participants) on any one host of the run, with room for
#: restarts and tools.  Fast DDS's default is 4.
DEFAULT_PEER_PARTICIPANTS = 32
#: Largest ``maxInitialPeersRange`` accepted (each unit is one more announcement per peer).
MAX_PEER_PARTICIPANTS = MUTATION_TRIES
#: Period of a reliable writer's heartbeats, [ns] (Fast DDS default: 3 s), with the heartbeat
#: piggybacked on every sample disabled.  Measured here: with piggybacks, every sample went
#: out with a HEARTBEAT and nearly every one drew an ACKNACK back (2,337 DATA+HB and 1,897
#: ACKNACK packets/s on loopback in a 30-agent lockstep run), so the acknowledgement traffic
#: doubled the packets per tick.  A periodic heartbeat still repairs a lost sample, within one
#: period on a link that lost it.  200 ms rather than 50: each heartbeat draws ACKNACKs, and at
#: 50 ms a follower's DDS event thread woke ~10 times per tick (0.16-0.21 ms CPU), its receive
#: thread ~5 (34-process lockstep run, per-thread counts from /proc); at 200 ms 6-8 and 3, and
#: the floor and the project each ran ~10 % faster (interleaved bench_distributed pairs).  No
#: datagram is lost on loopback in a steady run (the kernel's drop counters stay 0), so repair
#: speed matters only across a cut link (test_multihost: C's agents report again within 0.1 s).
HEARTBEAT_PERIOD_NS = 200_000_000
#: Receive buffer of every UDP socket, [bytes] (the kernel caps it at ``net.core.rmem_max``;
#: Linux's default buffer is 208 KiB).  Discovery of many participants at once overflows
#: small buffers, and every lost discovery datagram is sent again later: measured here at
#: 100 processes, 11.7 million datagrams dropped at the metatraffic sockets and 131-133 s
#: from spawn to "all nodes discovered"; with 4 MiB, 1.1-1.8 million and 108-110 s.  A
#: 34-process lockstep run dropped 6,000-7,000 at start-up and end, now none.
RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024

#: The two ways participants find each other (``spawn --discovery``).
DISCOVERY_SIMPLE = 'simple'
DISCOVERY_SERVER = 'server'
DISCOVERY_MODES = (DISCOVERY_SIMPLE, DISCOVERY_SERVER)
#: GUID prefix of the run's discovery server (Fast DDS's for server id 0, which its tools and
#: ``ROS_DISCOVERY_SERVER`` assume).
SERVER_GUID_PREFIX = '44.53.00.5f.45.50.52.4f.53.49.4d.41'
#: The server's UDP port is this plus the domain id: one port per domain, below every Fast
#: DDS port of domains 0..100 (7400 + 250 d + offsets) and the ephemeral range.
SERVER_PORT_BASE = 7300
PROFILE_SERVER_FILE = 'fastdds_discovery_server.xml'
SUPER_CLIENT_PROFILE_FILE = 'fastdds_super_client.xml'

# The UDP transport sends without blocking (``non_blocking_send``): a datagram that finds the
# socket's buffer full is dropped, and reliable delivery repairs it like a lost one.  With
# blocking sends a follower whose reader on another host missed a partition stalled in
# ``publish`` for 0.1-0.2 s about 0.45 s after the link came back (5 of 5 runs of the
# partition test, test_multihost.py), fell ten ticks behind the realtime clock and skipped them.
_PROFILE_TEMPLATE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>{transport_id}</transport_id>
      <type>UDPv4</type>
      <non_blocking_send>true</non_blocking_send>
      <receiveBufferSize>{receive_buffer}</receiveBufferSize>
      <interfaceWhiteList><address>{address}</address></interfaceWhiteList>{peer_range}
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="{profile_name}" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>{transport_id}</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
{prefix}      <builtin>
        <mutation_tries>{mutation_tries}</mutation_tries>{discovery}
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="reliable_writer" is_default_profile="true">
    <qos>
      <disable_heartbeat_piggyback>true</disable_heartbeat_piggyback>
    </qos>
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>{heartbeat_ns}</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


def escape(text: str) -> str:
    """
    Escape ``&``, ``<`` and ``>`` for XML text (what ``xml.sax.saxutils.escape`` does).

    Not that function: importing ``xml.sax.saxutils`` imports ``urllib.request`` and with it
    ``http.client``, ``email`` and OpenSSL's ``_hashlib``, about 7 MB resident in every node
    process, which imports this module.
    """
    return text.replace('&', '&amp;').replace('<', '&lt;').replace('>', '&gt;')


def _locator_list(tag: str, addresses: Sequence[str]) -> str:
    """``<tag>`` with one UDPv4 locator per address (port 0: Fast DDS picks the ports)."""
    locators = ''.join(f'\n          <locator><udpv4><address>{escape(a)}</address></udpv4>'
                       '</locator>' for a in addresses)
    return f'\n        <{tag}>{locators}\n        </{tag}>'


def discovery_server_port(domain_id: int) -> int:
    """Return the UDP port of the discovery server of a run on ``domain_id``."""
    return SERVER_PORT_BASE + int(domain_id)


def _server_locators(addresses: Sequence[str], port: int) -> str:
    """Return a metatraffic unicast locator list: ``port`` at each of ``addresses``."""
    locators = ''.join(
        f'\n              <locator><udpv4><address>{escape(a)}</address><port>{port}</port>'
        '</udpv4></locator>' for a in addresses)
    return (f'\n            <metatrafficUnicastLocatorList>{locators}'
            '\n            </metatrafficUnicastLocatorList>')


def _client_discovery(kind: str, servers: Sequence[str], port: int) -> str:
    """``<discovery_config>`` of a discovery client (``CLIENT`` or ``SUPER_CLIENT``)."""
    return (f'\n        <discovery_config>'
            f'\n          <discoveryProtocol>{kind}</discoveryProtocol>'
            f'\n          <discoveryServersList>'
            f'\n            <RemoteServer prefix="{SERVER_GUID_PREFIX}">'
            f'{_server_locators(servers, port).replace(chr(10) + "  ", chr(10) + "    ")}'
            f'\n            </RemoteServer>'
            f'\n          </discoveryServersList>'
            f'\n        </discovery_config>')


def ipv4_address(text: str, what: str = 'address') -> str:
    """Return ``text`` as a normalized IPv4 address; ValueError naming ``what`` otherwise."""
    try:
        return str(ipaddress.IPv4Address(text.strip()))
    except ValueError:
        raise ValueError(f'{what}: {text!r} is not an IPv4 address') from None


def parse_peers(text: str, what: str = '--peers') -> List[str]:
    """Split ``ADDR[,ADDR...]`` into normalized IPv4 addresses (ValueError if one is not)."""
    peers = [ipv4_address(p, what) for p in text.split(',') if p.strip()]
    if not peers:
        raise ValueError(f'{what}: {text!r} names no address')
    return peers


def profile_xml(interface: Optional[str] = None, peers: Sequence[str] = (),
                peer_participants: int = DEFAULT_PEER_PARTICIPANTS,
                discovery: str = DISCOVERY_SIMPLE, server_port: Optional[int] = None,
                role: str = 'CLIENT') -> str:
    """
    Return the Fast DDS profile of a process that may use ``interface`` only.

    Parameters
    ----------
    interface : str, optional
        The local IPv4 address DDS may use, the only one whitelisted (default: 127.0.0.1,
        with multicast discovery on loopback: the one-host profile).
    peers : sequence of str
        Addresses of the other hosts of the run.  When given, discovery is unicast only: the
        participant announces itself to every peer and to ``interface`` itself (its own
        host's other processes), and listens for discovery on ``interface`` only.  Without
        peers, discovery is multicast on ``interface``.
    peer_participants : int
        ``maxInitialPeersRange``: participant ids probed at each peer address; at least the
        number of ROS processes on the busiest host.
    discovery : str
        ``simple`` (above) or ``server``: the participant is a discovery ``role``
        (``CLIENT``, or ``SUPER_CLIENT`` for a tool that must see the whole graph) of the
        run's server at ``server_port``, reached at ``interface`` and at every peer (the one
        of them that runs it answers); then no multicast and no initial peers.
    server_port : int, optional
        The server's UDP port (:func:`discovery_server_port`); required with ``server``.
    role : str
        With ``server``: ``CLIENT`` (the nodes) or ``SUPER_CLIENT`` (tools).

    Raises ValueError for an address that is not IPv4, a range out of 1..400, an unknown
    discovery or role.

    """
    address = ipv4_address(interface or LOOPBACK_ADDRESS, 'interface')
    peer_list = [ipv4_address(p, 'peer') for p in peers]
    if not 1 <= peer_participants <= MAX_PEER_PARTICIPANTS:
        raise ValueError(f'peer participants: {peer_participants} is outside '
                         f'1..{MAX_PEER_PARTICIPANTS}')
    if discovery not in DISCOVERY_MODES:
        raise ValueError(f'discovery: {discovery!r} is not one of {", ".join(DISCOVERY_MODES)}')
    if role not in ('CLIENT', 'SUPER_CLIENT'):
        raise ValueError(f'role: {role!r} is not CLIENT or SUPER_CLIENT')
    discovery_xml = peer_range = ''
    if discovery == DISCOVERY_SERVER:
        if server_port is None:
            raise ValueError('discovery server: no port given')
        servers = [address] + [p for p in dict.fromkeys(peer_list) if p != address]
        discovery_xml = _client_discovery(role, servers, server_port)
    elif peer_list:
        own_first = [address] + [p for p in dict.fromkeys(peer_list) if p != address]
        peer_range = f'\n      <maxInitialPeersRange>{peer_participants}</maxInitialPeersRange>'
        # A metatraffic unicast locator of its own replaces Fast DDS's default multicast
        # discovery locator: discovery is unicast to the initial peers only.
        discovery_xml = (_locator_list('metatrafficUnicastLocatorList', [address])
                         + _locator_list('initialPeersList', own_first))
    loopback = address == LOOPBACK_ADDRESS and not peer_list
    return _PROFILE_TEMPLATE.format(
        transport_id='udp_loopback' if loopback else 'udp_interface',
        profile_name='loopback_only' if loopback else 'one_interface',
        address=escape(address), peer_range=peer_range, mutation_tries=MUTATION_TRIES,
        discovery=discovery_xml, heartbeat_ns=HEARTBEAT_PERIOD_NS,
        receive_buffer=RECEIVE_BUFFER_BYTES, prefix='')


def server_profile_xml(interface: Optional[str], server_port: int) -> str:
    """
    Return the profile of the run's discovery server: a ``SERVER`` participant on one address.

    The same transport as :func:`profile_xml` (whitelisted to ``interface``, default
    127.0.0.1), the GUID prefix :data:`SERVER_GUID_PREFIX`, and its discovery traffic at
    ``interface:server_port``.  Fast DDS's own ``fast-discovery-server`` tool is not used:
    whatever its XML says, it adds a UDP transport of its own without the whitelist (measured:
    it opens sockets on 0.0.0.0 and on eth0's address, and sends every datagram twice); a
    participant created from this profile opens sockets on ``interface`` only.
    """
    address = ipv4_address(interface or LOOPBACK_ADDRESS, 'interface')
    loopback = address == LOOPBACK_ADDRESS
    discovery = ('\n        <discovery_config>'
                 '\n          <discoveryProtocol>SERVER</discoveryProtocol>'
                 '\n        </discovery_config>'
                 f'\n        <metatrafficUnicastLocatorList>'
                 f'\n          <locator><udpv4><address>{escape(address)}</address>'
                 f'<port>{server_port}</port></udpv4></locator>'
                 '\n        </metatrafficUnicastLocatorList>')
    return _PROFILE_TEMPLATE.format(
        transport_id='udp_loopback' if loopback else 'udp_interface',
        profile_name='discovery_server', address=escape(address), peer_range='',
        mutation_tries=MUTATION_TRIES, discovery=discovery, heartbeat_ns=HEARTBEAT_PERIOD_NS,
        receive_buffer=RECEIVE_BUFFER_BYTES,
        prefix=f'      <prefix>{SERVER_GUID_PREFIX}</prefix>\n')


LOOPBACK_PROFILE = profile_xml()
#: Variables that would override or defeat the profile; removed from children's environment.
CONFLICTING = ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER',
               'ROS_SUPER_CLIENT')
#: The environment variable that chooses the ROS middleware, and the one the profile is for.
RMW_ENV = 'RMW_IMPLEMENTATION'
RMW_IMPLEMENTATION = 'rmw_fastrtps_cpp'


def middleware_error(env: Optional[Mapping[str, str]] = None) -> Optional[str]:
    """
    Return one line if ``env`` (default: this process's) chooses another middleware than Fast DDS.

    Unset or empty means ROS 2 Jazzy's default, Fast DDS.  Read from the environment only, so
    it can be called before rclpy is imported: loading rcl under a middleware that is not
    installed ends the process at once (status 102, measured with the PyPI wheels).
    """
    chosen = (os.environ if env is None else env).get(RMW_ENV, '')
    if chosen in ('', RMW_IMPLEMENTATION):
        return None
    return (f'{RMW_ENV}={chosen}: this package runs on Fast DDS only (its loopback DDS profile '
            f'is a Fast DDS profile); unset {RMW_ENV} or set {RMW_ENV}={RMW_IMPLEMENTATION}')


def write_profile(directory: Path, xml: str = LOOPBACK_PROFILE,
                  name: str = PROFILE_FILE) -> Path:
    """Write a Fast DDS profile (default: loopback only) into ``directory``; return its path."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / name
    path.write_text(xml)
    return path


def dds_environment(domain_id: int, profile_dir: Path,
                    base: Optional[Mapping[str, str]] = None, interface: Optional[str] = None,
                    peers: Sequence[str] = (),
                    peer_participants: int = DEFAULT_PEER_PARTICIPANTS,
                    discovery: str = DISCOVERY_SIMPLE) -> Dict[str, str]:
    """
    Environment for a child ROS process: Fast DDS, the profile of :func:`profile_xml`, the domain.

    Parameters
    ----------
    domain_id : int
        The run's own domain (1..100), so two runs on one network never hear each other; every
        host of a split run gives the same.
    profile_dir : Path
        Where the profile file is written.
    base : mapping, optional
        Environment to start from (default: this process's).
    interface, peers, peer_participants, discovery
        The network (:func:`profile_xml`); loopback only and simple discovery by default.
        With ``server`` discovery the profile of a super client (for ``ros2`` tools) is
        written beside the clients' (:data:`SUPER_CLIENT_PROFILE_FILE`).

    """
    lo, hi = DOMAIN_ID_RANGE
    if not lo <= domain_id <= hi:
        raise ValueError(f'domain_id must be in {lo}..{hi}, got {domain_id}')
    port = discovery_server_port(domain_id)
    xml = profile_xml(interface, peers, peer_participants, discovery, port)
    if discovery == DISCOVERY_SERVER:
        write_profile(Path(profile_dir), profile_xml(interface, peers, peer_participants,
                                                     discovery, port, 'SUPER_CLIENT'),
                      SUPER_CLIENT_PROFILE_FILE)
    env = _base_environment(domain_id, profile_dir, base)
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(write_profile(Path(profile_dir), xml))
    return env


def server_environment(domain_id: int, profile_dir: Path,
                       base: Optional[Mapping[str, str]] = None,
                       interface: Optional[str] = None) -> Dict[str, str]:
    """Environment of the run's discovery server process (:func:`server_profile_xml`)."""
    xml = server_profile_xml(interface, discovery_server_port(domain_id))
    env = _base_environment(domain_id, profile_dir, base)
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(write_profile(Path(profile_dir), xml,
                                                              PROFILE_SERVER_FILE))
    return env


def _base_environment(domain_id: int, profile_dir: Path,
                      base: Optional[Mapping[str, str]]) -> Dict[str, str]:
    """Return what every child gets but the profile: domain, middleware, range, home."""
    env = dict(os.environ if base is None else base)
    for key in CONFLICTING:
        env.pop(key, None)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env[RMW_ENV] = RMW_IMPLEMENTATION
    # SUBNET lets the profile's transports stand; LOCALHOST would replace them (and cap
    # discovery at 32 participants).  The whitelist keeps every socket on its one address.
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
    env.setdefault('HOME', str(Path(profile_dir)))
    env.setdefault('ROS_LOG_DIR', str(Path(profile_dir) / 'ros_log'))
    env['PYTHONUNBUFFERED'] = '1'
    return env


def loopback_environment(domain_id: int, profile_dir: Path,
                         base: Optional[Mapping[str, str]] = None) -> Dict[str, str]:
    """Environment for a child ROS process on loopback only (:func:`dds_environment`)."""
    return dds_environment(domain_id, profile_dir, base)
