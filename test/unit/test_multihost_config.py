"""A run split over hosts, without starting anything: the DDS profiles, ``--nodes``, errors."""

from pathlib import Path
import xml.etree.ElementTree as ET

from mas_sync_ros.core import codes
from mas_sync_ros.ros import dds
from mas_sync_ros.spawner import cli as spawn, plan
import pytest

pytestmark = pytest.mark.unit

NS = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def _addresses(root, path):
    return [a.text for a in root.findall(path, NS)]


def _locators(root, tag):
    return _addresses(root, f'.//p:builtin/p:{tag}/p:locator/p:udpv4/p:address')


def test_default_profile_is_loopback_only_with_multicast_discovery():
    root = ET.fromstring(dds.profile_xml())
    assert _addresses(root, './/p:interfaceWhiteList/p:address') == ['127.0.0.1']
    assert root.find('.//p:useBuiltinTransports', NS).text == 'false'
    assert _locators(root, 'initialPeersList') == []
    assert _locators(root, 'metatrafficUnicastLocatorList') == []
    assert dds.LOOPBACK_PROFILE == dds.profile_xml()
    # The writer profile (periodic heartbeats, none piggybacked) is in every profile.
    for xml in (dds.profile_xml(), dds.profile_xml('10.0.0.2', ['10.0.0.1'])):
        writer = ET.fromstring(xml).find('p:data_writer', NS)
        assert writer.find('.//p:disable_heartbeat_piggyback', NS).text == 'true'
        assert int(writer.find('.//p:heartbeatPeriod/p:nanosec', NS).text) == \
            dds.HEARTBEAT_PERIOD_NS


def test_interface_profile_whitelists_exactly_that_address_and_lists_the_peers():
    xml = dds.profile_xml('192.168.1.20', ['192.168.1.10', '192.168.1.30', '192.168.1.10'],
                          peer_participants=12)
    root = ET.fromstring(xml)
    assert _addresses(root, './/p:interfaceWhiteList/p:address') == ['192.168.1.20']
    assert '127.0.0.1' not in xml
    # Unicast discovery: to itself (processes of this host) and to each peer once; its own
    # metatraffic locator on its address replaces the multicast one.
    assert _locators(root, 'initialPeersList') == ['192.168.1.20', '192.168.1.10',
                                                   '192.168.1.30']
    assert _locators(root, 'metatrafficUnicastLocatorList') == ['192.168.1.20']
    assert root.find('.//p:maxInitialPeersRange', NS).text == '12'
    transport = root.find('.//p:transport_descriptor/p:transport_id', NS).text
    assert root.find('.//p:userTransports/p:transport_id', NS).text == transport
    # An interface without peers: that address only, multicast discovery on it.
    root = ET.fromstring(dds.profile_xml('10.1.2.3'))
    assert _addresses(root, './/p:interfaceWhiteList/p:address') == ['10.1.2.3']
    assert _locators(root, 'initialPeersList') == []


@pytest.mark.parametrize('interface, peers, count, words', [
    ('eth0', (), dds.DEFAULT_PEER_PARTICIPANTS, 'interface'),
    ('10.0.0.1', ('10.0.0.300',), dds.DEFAULT_PEER_PARTICIPANTS, 'peer'),
    ('10.0.0.1', ('10.0.0.2',), 0, 'peer participants'),
])
def test_profile_refuses_what_is_not_an_ipv4_address(interface, peers, count, words):
    with pytest.raises(ValueError, match=words):
        dds.profile_xml(interface, peers, count)


def test_environment_names_the_generated_profile(tmp_path):
    env = dds.dds_environment(7, tmp_path, {'ROS_STATIC_PEERS': 'x', 'ROS_LOCALHOST_ONLY': '1'},
                              interface='10.0.0.2', peers=['10.0.0.1'])
    assert env['ROS_DOMAIN_ID'] == '7' and env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    assert 'ROS_STATIC_PEERS' not in env and 'ROS_LOCALHOST_ONLY' not in env
    assert Path(env['FASTRTPS_DEFAULT_PROFILES_FILE']).read_text() == dds.profile_xml(
        '10.0.0.2', ['10.0.0.1'])
    assert dds.loopback_environment(7, tmp_path / 'lo', {})['FASTRTPS_DEFAULT_PROFILES_FILE']
    assert dds.parse_peers(' 10.0.0.1, 10.0.0.2 ,') == ['10.0.0.1', '10.0.0.2']


def test_nodes_selects_the_part_of_the_run():
    names = [n for n, _ in plan.node_commands(plan.RunConfig(Path('/p'), 'counterexample_3', 3,
                                                             Path('/o'), 7))]
    assert names == ['clock', 'monitor', 'fault_injector', 'leader', 'agent_01', 'agent_02',
                     'agent_03']
    assert plan.parse_nodes('all', 3) == plan.ALL_NODES

    def select(text, n=30, per_process=1):
        return [n for n, _ in plan.node_commands(plan.RunConfig(Path('/p'), 'x', n, Path('/o'), 7,
                                                                per_process=per_process,
                                                                nodes=plan.parse_nodes(text, n)))]
    assert select('infra', 3) == ['clock', 'monitor', 'fault_injector', 'leader']
    assert select('agents:2-3', 3) == ['agent_02', 'agent_03']
    assert select('infra,agents:1', 3) == ['clock', 'monitor', 'fault_injector', 'leader',
                                           'agent_01']
    # Groups of --agents-per-process fill each range from its first agent.
    assert select('agents:5-25,agents:2-3', per_process=10) == [
        'agents_002_003', 'agents_005_014', 'agents_015_024', 'agents_025_025']
    argv = dict(plan.node_commands(plan.RunConfig(Path('/p'), 'x', 30, Path('/o'), 7,
                                                  per_process=10,
                                                  nodes=plan.parse_nodes('agents:5-9', 30))))
    assert {'first_agent:=5', 'last_agent:=9'} <= set(argv['agents_005_009'])


@pytest.mark.parametrize('text, words', [
    ('', 'give all, infra'), ('infra,', 'give all, infra'), ('agents:0-2', 'agents 1..3'),
    ('agents:3-2', 'agents 1..3'), ('agents:4', 'agents 1..3'), ('hosts:1', 'not infra'),
    ('agents:1-2,agents:2-3', 'overlap'), ('all,infra', 'cannot be combined'),
    ('agents:a-b', 'not infra'),
])
def test_nodes_errors_say_what_is_wrong(text, words):
    with pytest.raises(ValueError, match=words):
        plan.parse_nodes(text, 3)


@pytest.mark.parametrize('argv, words', [
    (['--nodes', 'infra'], 'give --domain-id and --seed explicitly'),
    (['--nodes', 'agents:1', '--seed', '1'], 'give --domain-id explicitly'),
    (['--nodes', 'agents:1', '--domain-id', '5'], 'give --seed explicitly'),
    (['--nodes', 'agents:9', '--domain-id', '5', '--seed', '1'], 'agents 1..3'),
    (['--peers', '10.0.0.1'], '--peers needs --interface'),
    (['--interface', 'eth0'], "--interface: 'eth0' is not an IPv4 address"),
    (['--interface', '192.0.2.77'], 'is not an address of this host'),
    (['--interface', '127.0.0.1', '--peers', '10.0.0.1,x'], "--peers: 'x' is not"),
    (['--interface', '127.0.0.1', '--peers', '10.0.0.1', '--peer-participants', '0'],
     '--peer-participants: 0 is out of range'),
])
def test_split_run_usage_errors_exit_2_before_anything_starts(argv, words, capsys, tmp_path):
    code = spawn.main(['--scenario', 'counterexample_3', '--prefix', str(tmp_path / 'none'),
                       '--out', str(tmp_path / 'run'), *argv])
    assert code == codes.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith('spawn: error: ') and words in err, err
    assert not (tmp_path / 'run').exists()


def test_network_describes_itself():
    assert plan.LOOPBACK.describe() == 'loopback only (127.0.0.1)'
    net = plan.Network('10.0.0.2', ('10.0.0.1',), 8)
    assert net.describe() == ('interface 10.0.0.2 only, unicast discovery to 10.0.0.1 (and '
                              'itself), 8 participants per host')
    assert spawn.local_address_error('127.0.0.1') is None
