"""The spawner without processes: RunConfig -> argv, the exit policy, errors, dead children."""

import json
import os
from pathlib import Path
import time

from mas_sync_ros.core.codes import (EXIT_DEGRADED, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK,
                                     EXIT_USAGE, NODE_EXIT_CONFIG)
from mas_sync_ros.spawner import cli as spawn
from mas_sync_ros.spawner.plan import ALL_NODES, LiveAddress, node_commands, parse_nodes, RunConfig
from mas_sync_ros.spawner.supervise import (host_record, MAX_RESTARTS, SPAWN_FILE, SpawnRecord,
                                            Supervisor, with_run_id)
from mas_sync_ros.spawner.verdict import Ending, exit_verdict, Verdict
import pytest

pytestmark = pytest.mark.unit

#: The node argv of four command lines as spawn.main rendered them before RunConfig
#: (spawn.node_commands with the ``-p`` list main built; ``{out}`` stands for the run
#: directory, resolved).
DATA = Path(__file__).resolve().parents[1] / 'data'
REFERENCE = json.loads((DATA / 'spawn_argv_reference.json').read_text())


@pytest.mark.parametrize('case', sorted(REFERENCE))
def test_the_command_line_renders_every_node_as_before(case, tmp_path):
    out = tmp_path / case
    args = spawn.build_parser().parse_args(REFERENCE[case]['argv']
                                           + ['--prefix', '/p', '--out', str(out)])
    config = with_run_id(spawn.prepare(args))
    rendered = json.loads(json.dumps(node_commands(config)).replace(str(out.resolve()),
                                                                    '{out}'))
    assert rendered == REFERENCE[case]['commands']


def _config(**fields):
    return RunConfig(**{'prefix': Path('/p'), 'scenario': 'counterexample_3', 'n_agents': 3,
                        'out': Path('/o'), 'domain_id': 7, **fields})


def test_a_run_config_renders_typed_values_and_further_parameters_last():
    config = _config(horizon=3, protocol='plain', max_delay_ticks=1, run_id='rz',
                     parameters=(('tick_timeout', '1.0'), ('profile_callbacks', 'true')))
    argv = dict(node_commands(config))
    assert argv['clock'] == [
        '/p/mas_sync_ros/lib/mas_sync_ros/clock', '--ros-args', '-p',
        'scenario:=counterexample_3', '-p', 'seed:=1', '-p', 'mode:=lockstep', '-p',
        'horizon:=3.0', '-p', 'protocol:=plain', '-p', 'max_delay_ticks:=1', '-p',
        'run_id:=rz', '-p', 'tick_timeout:=1.0', '-p', 'profile_callbacks:=true']
    assert argv['agent_02'][:8] == ['/p/mas_sync_ros/lib/mas_sync_ros/follower',
                                    '--ros-args', '-r', '__ns:=/agent_02', '-p',
                                    'agent_id:=2', '-p', 'run_dir:=/o']
    assert config.scenario_parameters() == {'horizon': 3, 'protocol': 'plain',
                                            'max_delay_ticks': 1}


def test_only_the_monitor_gets_the_live_view_and_a_part_gets_only_its_nodes():
    cmds = dict(node_commands(_config(live=LiveAddress(9000, '127.0.0.1'))))
    assert [n for n, argv in cmds.items() if 'live_port:=9000' in argv] == ['monitor']
    assert cmds['monitor'][-4:] == ['-p', 'live_port:=9000', '-p', 'live_address:=127.0.0.1']
    part = _config(nodes=parse_nodes('agents:2-3', 3), per_process=10)
    assert [n for n, _ in node_commands(part)] == ['agents_002_003']
    assert [n for n, _ in node_commands(_config(nodes=ALL_NODES))][:4] == [
        'clock', 'monitor', 'fault_injector', 'leader']


def test_a_whole_run_gets_a_new_0600_key_and_a_part_or_no_run_key_none(tmp_path):
    import stat
    from mas_sync_ros.spawner.supervise import with_run_key
    out = tmp_path / 'run'
    out.mkdir()
    made = with_run_key(_config(out=out))
    key = out / 'run.key'
    assert made.run_key_file == str(key) and stat.S_IMODE(key.stat().st_mode) == 0o600
    assert len(key.read_bytes()) == 32
    argv = dict(node_commands(made))['clock']
    assert f'run_key_file:={key}' in argv
    assert key.read_bytes().hex() not in ' '.join(argv)  # the path, never the key
    assert with_run_key(_config(out=out, run_key_file='/given.key')).run_key_file == \
        '/given.key'
    assert not with_run_key(_config(out=out, make_run_key=False)).run_key_file
    assert not with_run_key(_config(out=out, nodes=parse_nodes('infra', 3))).run_key_file


def test_a_whole_run_draws_a_run_id_and_a_part_keeps_what_it_was_given():
    drawn = with_run_id(_config()).run_id
    assert drawn.startswith('r') and len(drawn) == 17
    assert with_run_id(_config(run_id='rgiven')).run_id == 'rgiven'
    assert with_run_id(_config(nodes=parse_nodes('infra', 3))).run_id == ''


# The exit policy: (how the run ended, the spawner's reasons, the summary's) -> verdict.
# None for the summary's reasons: no monitor on this host.
EXIT_POLICY = [
    (Ending(), [], [], Verdict(EXIT_OK, [])),
    (Ending(clock_status=0), [], [], Verdict(EXIT_OK, [])),
    (Ending(), [], None, Verdict(EXIT_OK, [])),
    (Ending(), ['follower process agent_02 died'], None,
     Verdict(EXIT_DEGRADED, ['follower process agent_02 died'])),
    (Ending(), ['injector died'], ['missing records'],
     Verdict(EXIT_DEGRADED, ['missing records', 'injector died'])),
    (Ending(), [], ['no summary.json: the monitor recorded nothing'],
     Verdict(EXIT_DEGRADED, ['no summary.json: the monitor recorded nothing'])),
    (Ending(failed='leader'), ['injector died'], ['late'],
     Verdict(EXIT_FAILED, ['leader failed'])),
    (Ending(clock_status=1), [], [], Verdict(EXIT_FAILED, ['clock failed'])),
    (Ending(failed='clock', clock_status=-11), [], [], Verdict(EXIT_FAILED,
                                                               ['clock failed'])),
    (Ending(interrupted=True, failed='leader', clock_status=1), ['x'], ['y'],
     Verdict(EXIT_INTERRUPTED, ['interrupted'])),
    (Ending(interrupted=True), [], None, Verdict(EXIT_INTERRUPTED, ['interrupted'])),
]


@pytest.mark.parametrize('ending, spawn_reasons, monitor_reasons, verdict', EXIT_POLICY)
def test_the_exit_policy(ending, spawn_reasons, monitor_reasons, verdict):
    assert exit_verdict(ending, spawn_reasons, monitor_reasons) == verdict


@pytest.mark.parametrize('argv, says', [
    (['--nodes', 'infra'], '--nodes infra: give --domain-id and --seed explicitly'),
    (['--nodes', 'agents:1-2', '--domain-id', '5', '--seed', '1', '--live'],
     '--live: the monitor runs on another host'),
    (['--real-time-factor', '0.5'], '--real-time-factor needs --mode realtime'),
    (['--run-id', '1234'], "--run-id: '1234' is not a run id"),
    (['--agents', '5'], '--agents: scenario counterexample_3 has a fixed graph of 3 agents'),
    (['--set', 'horizon=-1'], 'horizon'),
    (['--nodes', 'agents:3-4'], "--nodes: 'agents:3-4': the scenario has agents 1..3"),
    (['--seed', '-1'], '--seed: -1 is out of range: give 0..2147483647'),
    (['--run-key', 'KEYDIR/missing.key'], '--run-key: run_key_file: KEYDIR/missing.key: no such'),
    (['--run-key', 'KEYDIR/short.key'], 'short.key: 31 bytes, a key has at least 32'),
    (['--run-key', 'KEYDIR/open.key'], 'mode 0644 lets the group or others at the key'),
    (['--run-key', 'KEYDIR/good.key', '--no-run-key'], '--run-key and --no-run-key exclude'),
])
def test_a_bad_command_line_is_one_line_and_exit_2(argv, says, tmp_path, capsys):
    keys = tmp_path / 'keys'
    keys.mkdir()
    for name, size, mode in (('short', 31, 0o600), ('open', 32, 0o644), ('good', 32, 0o600)):
        (keys / f'{name}.key').write_bytes(bytes(size))
        (keys / f'{name}.key').chmod(mode)
    argv = [a.replace('KEYDIR', str(keys)) for a in argv]
    says = says.replace('KEYDIR', str(keys))
    code = spawn.main(['--scenario', 'counterexample_3', '--prefix', str(tmp_path / 'none'),
                       '--out', str(tmp_path / 'run'), *argv])
    err = capsys.readouterr().err
    assert code == EXIT_USAGE and says in err and err.count('\n') == 1, err
    assert not (tmp_path / 'run' / 'logs').exists()


class _Proc:
    """A child process that has exited with ``status`` (None: still running)."""

    def __init__(self, status=None):
        self.status = status

    def poll(self):
        return self.status


class _Group:
    """A ProcessGroup whose started children keep running."""

    def __init__(self, procs):
        self.procs = dict(procs)
        self.started = []

    def start(self, name, argv, env):
        self.started.append((name, list(argv)))
        self.procs[name] = _Proc()
        return self.procs[name]


def _supervisor(tmp_path, procs, **fields):
    config = _config(out=tmp_path, **fields)
    record = SpawnRecord(tmp_path, host_record(config))
    supervisor = Supervisor(config, _Group(procs), record, {})
    supervisor.watched = dict(procs)
    supervisor.commands = {name: ['argv', name] for name in procs}
    return supervisor


def test_a_dead_follower_is_ridden_out_and_restarted_a_bounded_number_of_times(tmp_path):
    sup = _supervisor(tmp_path, {'agent_02': _Proc(1), 'leader': _Proc()},
                      restart_followers=True)
    for k in range(1, MAX_RESTARTS + 1):
        assert sup._look() is None
        again = f'agent_02.restart{k}'
        # The same command line, told it restarts a follower of this run (its statistics
        # replace its predecessor's instead of being refused).
        assert sup.group.started[-1] == (again, ['argv', 'agent_02', '-p', 'restarted:=true'])
        sup.watched[again].status = -9
    assert sup._look() is None and len(sup.group.started) == MAX_RESTARTS
    assert [f['restarted_as'] for f in sup.record.failures] == [
        f'agent_02.restart{k}' for k in range(1, MAX_RESTARTS + 1)] + [None]
    spawned = json.loads((tmp_path / SPAWN_FILE).read_text())
    assert spawned['degraded_reasons'][0].startswith('follower process agent_02 died at ')
    assert spawned['host']['nodes'] == ['clock', 'monitor', 'fault_injector', 'leader',
                                        'agents:1-3']


@pytest.mark.parametrize('name, status, ends', [
    ('leader', 1, True), ('monitor', -11, True), ('agent_01', NODE_EXIT_CONFIG, True),
    ('agent_01', 1, False), ('fault_injector', 1, False), ('agent_01', 0, False),
])
def test_what_a_dead_process_does_to_the_run(tmp_path, name, status, ends):
    sup = _supervisor(tmp_path, {name: _Proc(status)})
    assert sup._look() == (name if ends else None)
    assert len(sup.record.reasons) == (0 if ends or status == 0 else 1)
    assert not sup.group.started  # no restart without restart_followers


#: A shell whose child ignores SIGINT and SIGTERM (as a node stuck in Fast DDS's teardown
#: with the GIL held does: its Python handlers never run); the shell ends at SIGINT.
DEAF_GRANDCHILD = """
python3 -c 'import signal, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.signal(signal.SIGTERM, signal.SIG_IGN)
print("ready", flush=True)
time.sleep(600)' &
wait
"""


@pytest.mark.parametrize('how', ['stop', 'stop_all'])
def test_a_child_left_in_a_stopped_process_group_is_killed(tmp_path, monkeypatch, how):
    from mas_sync_ros.spawner import supervise
    for name in ('SIGINT_GRACE_S', 'SIGTERM_GRACE_S', 'SIGKILL_WAIT_S'):
        monkeypatch.setattr(supervise, name, 0.5)
    group = supervise.ProcessGroup(tmp_path / 'logs')
    shell = group.start('terminal', ['bash', '-c', DEAF_GRANDCHILD], dict(os.environ))
    log = tmp_path / 'logs' / 'terminal.log'
    deadline = time.monotonic() + 30
    while 'ready' not in log.read_text() and time.monotonic() < deadline:
        time.sleep(0.05)
    members = supervise.group_members(shell.pid)
    assert len(members) == 2  # the shell and its deaf child
    group.stop('terminal') if how == 'stop' else group.stop_all()
    assert shell.poll() is not None
    assert supervise.group_members(shell.pid) == []


@pytest.mark.parametrize('argv, discovery', [
    # 4 infrastructure processes + one per follower process.
    (['--agents', '45'], 'simple'),                                 # 49 processes
    (['--agents', '46'], 'server'),                                 # 50
    (['--agents', '96'], 'server'),                                 # 100
    (['--agents', '300', '--agents-per-process', '10'], 'simple'),  # 34
    (['--agents', '96', '--discovery', 'simple'], 'simple'),
    (['--agents', '30', '--discovery', 'server'], 'server'),
    # A part of a run, or a run over hosts: every host must choose the same, so auto is simple.
    (['--agents', '96', '--nodes', 'infra', '--domain-id', '9', '--seed', '1'], 'simple'),
    (['--agents', '96', '--interface', '127.0.0.1', '--peers', '127.0.0.2'], 'simple'),
])
def test_auto_discovery_takes_the_server_for_a_large_run_on_one_host(argv, discovery, tmp_path):
    args = spawn.build_parser().parse_args(
        ['--scenario', 'clustered_manipulators', *argv, '--prefix', '/p', '--out',
         str(tmp_path / 'run')])
    assert args.discovery == (argv[argv.index('--discovery') + 1]
                              if '--discovery' in argv else 'auto')
    assert spawn.prepare(args).network.discovery == discovery
