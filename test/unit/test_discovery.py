"""
Discovery through a discovery server of the run (``spawn --discovery server``).

The client, super-client and server profiles (one address each, the server's port of the
domain).  The runs with a server are test/system/test_discovery_system.py.
"""

from pathlib import Path
import xml.etree.ElementTree as ET

from mas_sync_ros.core import codes
from mas_sync_ros.ros import dds
from mas_sync_ros.spawner import cli as spawn
import pytest

NS = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def _addresses(root, path):
    return [a.text for a in root.findall(path, NS)]


def _server_locators(root):
    path = './/p:RemoteServer/p:metatrafficUnicastLocatorList/p:locator/p:udpv4'
    return [(u.find('p:address', NS).text, int(u.find('p:port', NS).text))
            for u in root.findall(path, NS)]


@pytest.mark.unit
def test_client_profile_names_the_server_of_its_domain_and_nothing_else():
    port = dds.discovery_server_port(42)
    assert port == 7342
    root = ET.fromstring(dds.profile_xml(discovery='server', server_port=port))
    assert root.find('.//p:discoveryProtocol', NS).text == 'CLIENT'
    assert root.find('.//p:RemoteServer', NS).get('prefix') == dds.SERVER_GUID_PREFIX
    assert _server_locators(root) == [('127.0.0.1', port)]
    assert _addresses(root, './/p:interfaceWhiteList/p:address') == ['127.0.0.1']
    assert root.find('.//p:initialPeersList', NS) is None
    # A split run: the server is tried at this host's address and at every peer's.
    root = ET.fromstring(dds.profile_xml('10.0.0.2', ['10.0.0.1', '10.0.0.3'],
                                         discovery='server', server_port=port,
                                         role='SUPER_CLIENT'))
    assert root.find('.//p:discoveryProtocol', NS).text == 'SUPER_CLIENT'
    assert _server_locators(root) == [('10.0.0.2', port), ('10.0.0.1', port),
                                      ('10.0.0.3', port)]
    assert _addresses(root, './/p:interfaceWhiteList/p:address') == ['10.0.0.2']


@pytest.mark.unit
def test_server_profile_listens_on_one_address_at_the_domain_port():
    root = ET.fromstring(dds.server_profile_xml('10.0.0.1', 7342))
    assert root.find('.//p:discoveryProtocol', NS).text == 'SERVER'
    assert root.find('.//p:rtps/p:prefix', NS).text == dds.SERVER_GUID_PREFIX
    assert _addresses(root, './/p:interfaceWhiteList/p:address') == ['10.0.0.1']
    assert root.find('.//p:useBuiltinTransports', NS).text == 'false'
    loc = root.find('.//p:builtin/p:metatrafficUnicastLocatorList/p:locator/p:udpv4', NS)
    assert loc.find('p:address', NS).text == '10.0.0.1'
    assert loc.find('p:port', NS).text == '7342'
    assert '127.0.0.1' in dds.server_profile_xml(None, 7301)


@pytest.mark.unit
def test_environments_of_clients_and_server(tmp_path):
    env = dds.dds_environment(9, tmp_path, {'ROS_DISCOVERY_SERVER': 'x'}, discovery='server')
    assert 'ROS_DISCOVERY_SERVER' not in env
    client = Path(env['FASTRTPS_DEFAULT_PROFILES_FILE']).read_text()
    assert client == dds.profile_xml(discovery='server', server_port=7309)
    tool = (tmp_path / dds.SUPER_CLIENT_PROFILE_FILE).read_text()
    assert '<discoveryProtocol>SUPER_CLIENT</discoveryProtocol>' in tool
    server = dds.server_environment(9, tmp_path, {})
    assert Path(server['FASTRTPS_DEFAULT_PROFILES_FILE']).read_text() == \
        dds.server_profile_xml(None, 7309)
    assert server['ROS_DOMAIN_ID'] == '9' and server['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    # The simple default writes no super-client profile and names no server.
    env = dds.dds_environment(9, tmp_path / 'simple', {})
    assert 'discoveryProtocol' not in Path(env['FASTRTPS_DEFAULT_PROFILES_FILE']).read_text()
    assert not (tmp_path / 'simple' / dds.SUPER_CLIENT_PROFILE_FILE).exists()


@pytest.mark.unit
@pytest.mark.parametrize('kwargs, words', [
    ({'discovery': 'multicast'}, 'discovery'),
    ({'discovery': 'server'}, 'port'),
    ({'discovery': 'server', 'server_port': 7301, 'role': 'SERVER'}, 'role'),
])
def test_profile_refuses_an_unknown_discovery(kwargs, words):
    with pytest.raises(ValueError, match=words):
        dds.profile_xml(**kwargs)


@pytest.mark.unit
def test_spawn_refuses_an_unknown_discovery_with_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        spawn.main(['--discovery', 'gossip'])
    assert exc.value.code == codes.EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert "invalid choice: 'gossip'" in err[-1]
