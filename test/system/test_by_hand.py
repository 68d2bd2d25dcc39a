"""
The README's "Run it by hand" commands, run as written: one process per terminal, no spawner.

ros2cli is not installed here, so a ``ros2`` on PATH does what ``ros2 run`` and ``ros2 pkg
prefix`` do for this package (exec ``lib/mas_sync_ros/<node>`` with the arguments given; the
package's prefix).  The README's ``source install/setup.bash`` is the package environment
the spawner builds; its ``ROS_DOMAIN_ID=42`` becomes the test's own domain.
"""

import json
import os
from pathlib import Path
import re
import subprocess
import time

from mas_sync_ros.core.links import LinkSchedule
from mas_sync_ros.core.rundir import existing, RUN_FILES
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.core.tracefile import read_trace
from mas_sync_ros.ros.dds import LOOPBACK_PROFILE
from mas_sync_ros.spawner import build, supervise
import numpy as np
import pytest
from support import runs
import yaml

pytestmark = pytest.mark.system

README = Path(__file__).resolve().parents[2] / 'README.md'
SECTION = '## Run it by hand'
#: What ``ros2 run`` and ``ros2 pkg prefix`` do (ros2cli's ``run`` execs the executable).
ROS2_SHIM = """#!/usr/bin/env bash
case "$1 $2" in
  "run mas_sync_ros") node=$3; shift 3
    exec "$MAS_PREFIX/mas_sync_ros/lib/mas_sync_ros/$node" "$@";;
  "pkg prefix") echo "$MAS_PREFIX/$3";;
  *) echo "ros2 (test shim): not supported: $*" >&2; exit 2;;
esac
"""
#: A run by hand against the simulation of its links.json.
TOLERANCE = 1e-9
#: Longest a by-hand run with a refused configuration may take to end, [s].
REFUSAL_END_S = 10.0


def readme_blocks():
    """Return the ```bash blocks of the README's by-hand section, as lists of lines."""
    text = README.read_text()
    start = text.index(SECTION)
    end = text.index('\n## ', start + len(SECTION))
    return [block.strip().splitlines()
            for block in re.findall(r'```bash\n(.*?)```', text[start:end], re.S)]


def _setup_lines(block, domain):
    """Return a terminal's set-up lines (``source`` is the test's environment; its domain)."""
    lines = [line for line in block if not line.startswith('source ')]
    return [re.sub(r'ROS_DOMAIN_ID=\d+', f'ROS_DOMAIN_ID={domain}', line) for line in lines]


def _environment(prefix, tmp_path):
    shim_dir = tmp_path / 'bin'
    shim_dir.mkdir(exist_ok=True)
    shim = shim_dir / 'ros2'
    if not shim.exists():
        # Written once per test and by rename: a terminal of this test may be running it
        # already, and writing into an executable that runs fails (ETXTBSY).
        part = shim_dir / 'ros2.part'
        part.write_text(ROS2_SHIM)
        part.chmod(0o755)
        os.replace(part, shim)
    env = build.package_environment(prefix, dict(os.environ))
    env['PATH'] = f'{shim_dir}{os.pathsep}{env["PATH"]}'
    env['MAS_PREFIX'] = str(Path(prefix).resolve())
    return env


def _assert_loopback_profile_installed(prefix):
    """Without the profile the README's terminals would run Fast DDS on every interface."""
    profile = Path(prefix) / 'mas_sync_ros' / 'share' / 'mas_sync_ros' / 'config' / \
        'fastdds_loopback.xml'
    assert profile.read_text() == LOOPBACK_PROFILE


def start_terminals(group, prefix, tmp_path, domain, edit=None):
    """Start each README node line as its own terminal (bash) in ``tmp_path/work``."""
    setup, nodes = readme_blocks()[1:3]  # the ROS 2 install's: per terminal
    work = tmp_path / 'work'
    work.mkdir(exist_ok=True)  # a second run in the same terminals' directory
    env = _environment(prefix, tmp_path)
    _assert_loopback_profile_installed(prefix)
    names = []
    for k, line in enumerate(nodes):
        if edit is not None:
            line = edit(line)
        name = f'terminal_{k}_' + re.search(r'mas_sync_ros (\w+)', line).group(1)
        script = '\n'.join([f'cd {work}', *_setup_lines(setup, domain), line])
        group.start(name, ['bash', '-c', script], env)
        names.append(name)
    return work, names


def wait_all(group, timeout_s):
    """
    Wait for every process of ``group`` to exit.

    Returns ``({name: status}, seconds to the last exit)`` counted from the moment a FATAL
    line was logged and every process had logged its first line (None without a FATAL line):
    how long the run took to end once all its nodes were up and one had refused.
    """
    t0 = time.monotonic()
    fatal_at = None
    while time.monotonic() - t0 < timeout_s and any(p.poll() is None
                                                    for p in group.procs.values()):
        logs = [log.read_text() for log in group.log_dir.glob('*.log')]
        if fatal_at is None and any('FATAL' in text for text in logs) and \
                len(logs) == len(group.procs) and all(logs):
            fatal_at = time.monotonic()
        time.sleep(0.1)
    codes = {n: p.poll() for n, p in group.procs.items()}
    return codes, None if fatal_at is None else time.monotonic() - fatal_at


def test_the_readme_params_files_are_the_installed_ones(prefix):
    """The README's params files exist in the install, one ``/**`` section each."""
    config = Path(prefix) / 'mas_sync_ros' / 'share' / 'mas_sync_ros' / 'config'
    for name in ('three_agents.yaml', 'demo.yaml'):
        data = yaml.safe_load((config / name).read_text())
        params = data['/**']['ros__parameters']
        assert {'scenario', 'seed', 'mode', 'horizon', 'run_dir'} <= set(params)
        load_scenario(params['scenario'])  # a packaged scenario
    block = readme_blocks()[1]
    assert any('three_agents.yaml' in line for line in block)
    # The profile the README has every terminal use is the spawner's.
    assert (config / 'fastdds_loopback.xml').read_text() == LOOPBACK_PROFILE
    assert any('fastdds_loopback.xml' in line for line in block)


def test_the_readme_three_agent_run_by_hand(prefix, tmp_path):
    """Seven terminals as the README writes them: every node exits 0, equal to the simulation."""
    with supervise.ProcessGroup(tmp_path / 'logs') as group:
        work, names = start_terminals(group, prefix, tmp_path, runs.domain(31))
        codes, _ = wait_all(group, 120)
    logs = {n: (tmp_path / 'logs' / f'{n}.log').read_text() for n in names}
    # A node still alive (None) has dumped its stacks at the end of its log (run_node).
    assert codes == dict.fromkeys(codes, 0), (codes, {
        n: logs[n][-800 if codes[n] else -6000:] for n in codes if codes[n] != 0})
    # The followers, started in '/', took their agents' namespaces (and said so).
    for k in (1, 2, 3):
        log = next(v for v in logs.values() if f'[agent_0{k}.follower]' in v)
        assert f'running in /agent_0{k}' in log
    out = work / 'runs' / 'by_hand'
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['bag_complete'] is True and summary['missing_records'] == [0, 0, 0]
    sc = load_scenario('counterexample_3', ['horizon=10', 'mode=sampled'])
    res = simulate(sc, seed=1, schedule=LinkSchedule.load(out / 'links.json', sc.topology))
    tr = read_trace(out / 'trace.csv')
    np.testing.assert_allclose(tr['t'], res.t)
    np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=0, atol=TOLERANCE)
    assert sorted(p.name for p in (out / 'agents').iterdir()) == [
        'agent_01.json', 'agent_02.json', 'agent_03.json']


def test_a_clock_given_another_horizon_ends_the_run_by_hand(prefix, tmp_path):
    """``-p horizon:=5.0`` on the clock only: every node ends within seconds, naming the key."""
    def clock_horizon(line):
        return line + ' -p horizon:=5.0' if 'mas_sync_ros clock' in line else line

    with supervise.ProcessGroup(tmp_path / 'logs') as group:
        _, names = start_terminals(group, prefix, tmp_path, runs.domain(32), clock_horizon)
        codes, ending = wait_all(group, 60)
    logs = {n: (tmp_path / 'logs' / f'{n}.log').read_text() for n in names}
    assert all(c not in (0, None) for c in codes.values()), codes
    clock = next(v for n, v in logs.items() if n.endswith('clock'))
    assert 'FATAL' in clock and 'horizon: clock 5.0, ' in clock and ' 10.0' in clock, clock
    follower = next(v for n, v in logs.items() if n.endswith('follower'))
    fatal = [line for line in follower.splitlines() if 'FATAL' in line]
    assert len(fatal) == 1 and 'horizon: clock 5.0, /agent_0' in fatal[0], follower
    assert all(codes[n] == 2 for n in names), codes
    assert ending is not None and ending <= REFUSAL_END_S, ending


def test_a_follower_given_another_seed_is_refused_and_the_run_ends(prefix, tmp_path):
    """One follower with ``-p seed:=2``: it and the clock say so, the rest end with status 1."""
    def other_seed(line):
        return line + ' -p seed:=2' if line.endswith('agent_id:=2') else line

    with supervise.ProcessGroup(tmp_path / 'logs') as group:
        _, names = start_terminals(group, prefix, tmp_path, runs.domain(33), other_seed)
        codes, ending = wait_all(group, 90)
    logs = {n: (tmp_path / 'logs' / f'{n}.log').read_text() for n in names}
    odd = next(n for n, v in logs.items() if '[agent_02.follower]' in v)
    assert codes[odd] == 2 and 'seed: clock 1, /agent_02/follower 2' in logs[odd], logs[odd]
    clock = next(n for n in names if n.endswith('clock'))
    assert codes[clock] == 2 and 'refusing to start: /agent_02/follower' in logs[clock]
    others = [n for n in names if n not in (odd, clock)]
    assert all(codes[n] == 1 for n in others), codes
    assert all('refused the run' in logs[n] for n in others)
    assert ending is not None and ending <= REFUSAL_END_S, ending


def _digests(root):
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob('*'))
            if p.is_file()}


def test_a_second_run_by_hand_into_the_same_run_dir_is_refused_and_ends(prefix, tmp_path):
    """The README's seven terminals twice: the first run stays byte for byte, the second ends."""
    def short(line):
        return line + ' -p horizon:=2.0'  # on every node: one configuration

    domain = runs.domain(35)
    with supervise.ProcessGroup(tmp_path / 'logs_1') as group:
        work, _ = start_terminals(group, prefix, tmp_path, domain, short)
        codes, _ = wait_all(group, 120)
    assert codes == dict.fromkeys(codes, 0), codes
    out = work / 'runs' / 'by_hand'
    first = _digests(out)
    assert {'trace.csv', 'summary.json', 'links.json', 'agents/agent_03.json'} <= set(first)
    with supervise.ProcessGroup(tmp_path / 'logs_2') as group:
        _, names = start_terminals(group, prefix, tmp_path, domain, short)
        codes, ending = wait_all(group, 90)
    logs = {n: (tmp_path / 'logs_2' / f'{n}.log').read_text() for n in names}
    assert _digests(out) == first
    writers = [n for n in names if n.endswith(('monitor', 'fault_injector', 'follower'))]
    for n in writers:  # each refuses its own files with one line saying what to do
        fatal = [line for line in logs[n].splitlines() if 'FATAL' in line]
        assert codes[n] == 2 and len(fatal) == 1, (n, codes[n], logs[n][-800:])
        assert 'holds a run already' in fatal[0] and '-p run_dir:=' in fatal[0], fatal
    clock = next(n for n in names if n.endswith('clock'))
    assert codes[clock] == 1 and 'refusing to start: /' in logs[clock], logs[clock][-1500:]
    assert 'could not start (run_dir: runs/by_hand holds a run already' in logs[clock]
    leader = next(n for n in names if n.endswith('leader'))
    assert codes[leader] == 1 and 'refused the run' in logs[leader], logs[leader][-800:]
    assert ending is not None and ending <= REFUSAL_END_S, ending


def test_a_node_that_dies_before_the_start_ends_the_run_by_hand(prefix, tmp_path):
    """The monitor ends (SIGTERM) while the clock waits for agent 3: the run ends, naming it."""
    import signal
    held_back = []

    def hold_back_agent_3(line):
        if line.endswith('agent_id:=3'):
            held_back.append(line)
            return 'sleep 600  # mas_sync_ros follower: started below, once the monitor is gone'
        return line

    with supervise.ProcessGroup(tmp_path / 'logs') as group:
        work, names = start_terminals(group, prefix, tmp_path, runs.domain(37),
                                      hold_back_agent_3)
        clock_log = tmp_path / 'logs' / f'{names[0]}.log'
        monitor = next(n for n in names if n.endswith('monitor'))
        # The monitor is up (its progress timer runs) and the clock waits for agent 3.
        runs.wait_for_line(tmp_path / 'logs' / f'{monitor}.log', 'waiting for the first samples',
                           timeout_s=60.0)
        runs.wait_for_line(clock_log, 'start-up: waiting for', timeout_s=60.0)
        time.sleep(2.0)  # the clock has the monitor in its graph by now
        os.killpg(group.procs[monitor].pid, signal.SIGTERM)
        t0 = time.monotonic()
        runs.wait_for_line(clock_log, 'refusing to start', timeout_s=30.0)
        took = time.monotonic() - t0
        # A node started after the refusal hears it (latched) and ends too.
        script = '\n'.join([f'cd {work}', *_setup_lines(readme_blocks()[1], runs.domain(37)),
                            held_back[0]])
        os.killpg(group.procs.pop(names[-1]).pid, signal.SIGKILL)  # the sleeping stand-in
        group.start('late_follower', ['bash', '-c', script], _environment(prefix, tmp_path))
        # The clock stays up until it has heard every node of the run (the late follower may
        # end before its announcement reaches it), at most REFUSAL_LINGER_S (60 s).
        codes, _ = wait_all(group, 90)
    logs = {n: (tmp_path / 'logs' / f'{n}.log').read_text() for n in codes}
    clock = logs[names[0]]
    assert 'refusing to start: /monitor has gone before the start' in clock, clock[-1500:]
    assert took <= REFUSAL_END_S, took
    assert codes[names[0]] == 1
    for n in codes:
        if n not in (names[0], monitor):
            assert codes[n] == 1 and 'refused the run' in logs[n], (n, codes[n], logs[n][-600:])
    # A run that never started leaves nothing a retry into the same run_dir would refuse.
    assert existing(work / 'runs' / 'by_hand', RUN_FILES) == []


@pytest.mark.slow
def test_the_readme_thirty_agent_loop(prefix, tmp_path):
    """The README's 30-agent block as written, with demo.yaml's horizon cut to 1 s."""
    config = Path(prefix) / 'mas_sync_ros' / 'share' / 'mas_sync_ros' / 'config'
    data = yaml.safe_load((config / 'demo.yaml').read_text())
    data['/**']['ros__parameters']['horizon'] = 1.0
    short = tmp_path / 'demo_1s.yaml'
    short.write_text(yaml.safe_dump(data))
    first, loop = readme_blocks()[0], readme_blocks()[3]
    # The PyPI block's variables and exports (its build and run lines are the others).
    setup = [line for line in first if line.startswith(('N=', 'C=', 'export '))]
    lines = [re.sub(r'^P=\S+', f'P={short}', line) for line in loop]
    assert sum(line.startswith('P=') for line in loop) == 1 and lines[-1] == 'wait'
    work = Path(prefix).parent  # $PWD/install is the install
    _assert_loopback_profile_installed(prefix)
    script = '\n'.join([f'cd {work}', *_setup_lines(setup, runs.domain(34)), *lines])
    with supervise.ProcessGroup(tmp_path / 'logs') as group:
        group.start('terminal', ['bash', '-c', script], _environment(prefix, tmp_path))
        codes, _ = wait_all(group, 300)
    log = (tmp_path / 'logs' / 'terminal.log').read_text()
    assert codes == {'terminal': 0}, log[-3000:]
    assert log.count('running in /agent_') == 30
    (out,) = (work / 'runs' / 'demo_by_hand').iterdir()  # the block's new run directory
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['bag_complete'] is True and summary['missing_records'] == [0] * 30
    sc = load_scenario('paper_manipulators_30', ['horizon=1', 'mode=sampled'])
    res = simulate(sc, seed=1, schedule=LinkSchedule.load(out / 'links.json', sc.topology))
    tr = read_trace(out / 'trace.csv')
    np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=0, atol=TOLERANCE)


def test_the_readme_pypi_block_as_written_twice_from_a_clone(tmp_path):
    """The README's first by-hand block, as written, twice: two complete runs, neither touched."""
    clone = tmp_path / 'clone'
    runs.clone_of_this_tree(clone)
    block = readme_blocks()[0]
    assert block[0].startswith('bash scripts/setup_env.sh') and 'ros2' not in ' '.join(
        line.split('#')[0] for line in block), block  # no ros2cli
    script = '\n'.join(['set -e', f'cd {clone}', *_setup_lines(block, runs.domain(38))])
    finished = {}
    for k in (1, 2):
        proc = subprocess.run(['bash', '-c', script], capture_output=True, text=True,
                              timeout=240, env=runs.fresh_shell_environment())
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        made = sorted((clone / 'runs' / 'by_hand').iterdir())
        assert len(made) == k, made
        finished[made[-1]] = _digests(made[-1])
        time.sleep(1.0)  # the next run's directory is named by another second
    sc = load_scenario('counterexample_3', ['horizon=10', 'mode=sampled'])
    for out, digest in finished.items():
        assert _digests(out) == digest  # the second run left the first as it was
        summary = json.loads((out / 'summary.json').read_text())
        assert summary['bag_complete'] is True and summary['missing_records'] == [0, 0, 0]
        res = simulate(sc, seed=1, schedule=LinkSchedule.load(out / 'links.json', sc.topology))
        tr = read_trace(out / 'trace.csv')
        np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=0,
                                   atol=TOLERANCE)
        assert (out / 'report' / 'errors_grid.png').is_file()  # the block's last line
        assert sorted(p.name for p in (out / 'agents').iterdir()) == [
            'agent_01.json', 'agent_02.json', 'agent_03.json']


def test_the_readme_run_by_hand_with_plant_nodes(prefix, tmp_path):
    """The three-agent run by hand with the README's plant nodes ("Drive your own robot")."""
    text = README.read_text()
    start = text.index('## Drive your own robot')
    block = re.findall(r'```bash\n(.*?)```', text[start:text.index('\n## ', start + 5)],
                       re.S)[0].strip().splitlines()
    assert len(block) == 1 and 'mas_sync_ros plant' in block[0]
    domain = runs.domain(36)
    with supervise.ProcessGroup(tmp_path / 'logs') as group:
        # The followers as the README says: each with -p plant:=external.
        work, names = start_terminals(
            group, prefix, tmp_path, domain,
            edit=lambda line: line + ' -p plant:=external' if ' follower ' in line else line)
        setup = readme_blocks()[1]  # the ROS 2 install's terminal set-up
        script = '\n'.join([f'cd {work}', *_setup_lines(setup, domain), block[0], 'wait'])
        group.start('terminal_plants', ['bash', '-c', script], _environment(prefix, tmp_path))
        codes, _ = wait_all(group, 180)
    logs = {n: (tmp_path / 'logs' / f'{n}.log').read_text() for n in codes}
    assert codes == dict.fromkeys(codes, 0), (codes, {n: logs[n][-3000:] for n in codes})
    assert logs['terminal_plants'].count('every plant reached the horizon') == 3
    out = work / 'runs' / 'by_hand'
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['bag_complete'] is True and summary['missing_records'] == [0, 0, 0]
    sc = load_scenario('counterexample_3', ['horizon=10', 'mode=sampled'])
    res = simulate(sc, seed=1, schedule=LinkSchedule.load(out / 'links.json', sc.topology))
    tr = read_trace(out / 'trace.csv')
    np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=0, atol=TOLERANCE)
    for a in (1, 2, 3):  # every state came from the agent's plant node
        stats = json.loads((out / 'agents' / f'agent_{a:02d}.json').read_text())
        assert stats['plant']['states_used'] == 1001 and stats['plant']['commands_sent'] == 1000
