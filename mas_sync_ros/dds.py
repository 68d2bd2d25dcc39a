"""
Environment for every ROS process the project starts: loopback only, own domain.

Fast DDS with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` tries only 32 participant ids, so
runs of more than ~30 processes do not fully discover.  The profile below (measured here: 100
processes discover) disables the builtin transports and uses one UDPv4 transport whitelisted
to 127.0.0.1, with multicast discovery on loopback: no packet leaves the host.  This module
does not import rclpy: the spawn script and the tests call it before starting processes.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Dict, Mapping, Optional

#: Participant-port slots each process tries; above the largest process count we run.
MUTATION_TRIES = 400
PROFILE_FILE = 'fastdds_loopback.xml'
#: Period of a reliable writer's heartbeats, [ns] (Fast DDS default: 3 s), with the heartbeat
#: piggybacked on every sample disabled.  Measured here: with piggybacks, every sample went
#: out with a HEARTBEAT and nearly every one drew an ACKNACK back (2,337 DATA+HB and 1,897
#: ACKNACK packets/s on loopback in a 30-agent lockstep run), so the acknowledgement traffic
#: doubled the packets per tick.  A periodic heartbeat still repairs a lost sample, within one
#: period on a link that lost it.
HEARTBEAT_PERIOD_NS = 50_000_000
LOOPBACK_PROFILE = f"""<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="loopback_only" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>udp_loopback</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin><mutation_tries>{MUTATION_TRIES}</mutation_tries></builtin>
    </rtps>
  </participant>
  <data_writer profile_name="reliable_writer" is_default_profile="true">
    <qos>
      <disable_heartbeat_piggyback>true</disable_heartbeat_piggyback>
    </qos>
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>{HEARTBEAT_PERIOD_NS}</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""
#: Variables that would override or defeat the profile; removed from children's environment.
CONFLICTING = ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER',
               'ROS_SUPER_CLIENT')
#: Domain ids the project uses (0-100 keeps Fast DDS ports out of the ephemeral range).
DOMAIN_ID_RANGE = (1, 100)


def write_profile(directory: Path) -> Path:
    """Write the loopback-only Fast DDS profile into ``directory``; return its path."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / PROFILE_FILE
    path.write_text(LOOPBACK_PROFILE)
    return path


def loopback_environment(domain_id: int, profile_dir: Path,
                         base: Optional[Mapping[str, str]] = None) -> Dict[str, str]:
    """
    Environment for a child ROS process: the loopback profile and ``ROS_DOMAIN_ID``.

    Parameters
    ----------
    domain_id : int
        The run's own domain (1..100), so two runs on one host never hear each other.
    profile_dir : Path
        Where the profile file is written.
    base : mapping, optional
        Environment to start from (default: this process's).

    """
    lo, hi = DOMAIN_ID_RANGE
    if not lo <= domain_id <= hi:
        raise ValueError(f'domain_id must be in {lo}..{hi}, got {domain_id}')
    env = dict(os.environ if base is None else base)
    for key in CONFLICTING:
        env.pop(key, None)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    # SUBNET lets the profile's transports stand; LOCALHOST would replace them (and cap
    # discovery at 32 participants).  The whitelist keeps every socket on 127.0.0.1.
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(write_profile(Path(profile_dir)))
    env.setdefault('HOME', str(Path(profile_dir)))
    env.setdefault('ROS_LOG_DIR', str(Path(profile_dir) / 'ros_log'))
    env['PYTHONUNBUFFERED'] = '1'
    return env
