"""
Writers the run did not start, appearing mid-run on one topic each (issue 21).

Each case: a 3-agent lockstep counterexample_3 run; 1 s into it (sim time) a rogue process
(``test/support/rogue.py``), started with the run, creates a writer on one topic and writes
what would change the run if it were taken.
Every case must be reported (``foreign_writers`` names the topic), degrade the run, reach the
horizon, and, where the writer lacked the run id, leave the results equal to the simulation.
Each case runs ``MAS_SYNC_INTRUDER_REPEATS`` times (default 2, about 25 s a run): one run
proves nothing.
"""

import json
import os
from pathlib import Path
import re
import sys
import time

from mas_sync_ros.core import codes
from mas_sync_ros.ros.dds import loopback_environment
from mas_sync_ros.spawner import build, supervise
import pytest
from support import runs

pytestmark = [pytest.mark.system, pytest.mark.slow]

ROGUE = Path(__file__).resolve().parents[1] / 'support' / 'rogue.py'
#: Times each case runs (the note's measurement used more).
REPEATS = int(os.environ.get('MAS_SYNC_INTRUDER_REPEATS', '2'))
#: Sim seconds of each run (control period 0.01 s: 1200 ticks).
HORIZON_S = 12.0
#: The tick from which the rogue writes: it is started with the run, so that the run is well
#: under way when its writer appears, however long its own start takes.
ROGUE_FROM_TICK = 100
#: The latest first tick at which a case still means something: half the run to go.
ROGUE_LATEST_TICK = 600
#: The topics, each with the rogue alone on it.
TOPICS = ['/links', '/clock', '/leader/state', '/agent_02/state', '/tick_done', '/ready']


def _wait_for_run_id(out: Path, timeout_s: float = 60.0) -> str:
    """Return the run id from the spawner's ``spawn.json`` once it is written."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            return json.loads((out / 'spawn.json').read_text())['host']['run_id']
        except (OSError, ValueError, KeyError):
            time.sleep(0.05)
    raise AssertionError(f'{out}: no spawn.json after {timeout_s} s')


def _intruded_run(prefix, tmp_path, topic, offset, rogue_args=(), copy_run_id=False,
                  from_tick=ROGUE_FROM_TICK, spawn_args=()):
    """Run with a rogue on ``topic`` from tick ``from_tick``; return (exit status, summary)."""
    out = tmp_path / 'run'
    domain = runs.domain(offset)
    group = supervise.ProcessGroup(tmp_path / 'logs')
    with group:
        run = group.start('run', runs.spawn_argv(prefix, out, domain, HORIZON_S)
                          + list(spawn_args), dict(os.environ))
        run_id = _wait_for_run_id(out)
        args = [*rogue_args, '--after-tick', str(from_tick)]
        if copy_run_id:  # a peer that read the run id off the wire
            args += ['--run-id', run_id]
        env = build.package_environment(prefix, loopback_environment(domain, tmp_path / 'dds'))
        group.start('rogue', [sys.executable, str(ROGUE), topic, *args], env)
        code = run.wait(timeout=240)
    summary = json.loads((out / 'summary.json').read_text())
    log = (tmp_path / 'logs' / 'rogue.log').read_text()
    first = re.search(r'rogue: heard tick (\d+), writing', log)
    assert first and int(first.group(1)) <= max(from_tick, ROGUE_LATEST_TICK), \
        f'the rogue did not write when it was to: {log[-500:]!r}'
    writers = summary['foreign_writers'].get(topic, [])
    # For the note: which tell saw it (graph: the rogue's node name; data: unattributed).
    print(f'{topic}: exit {code}, rogue from tick {first.group(1)}, graph '
          f'{"/rogue" in writers}, data {summary["foreign_messages"].get(topic)}, '
          f'reasons {summary["degraded_reasons"]}')
    return code, summary


@pytest.mark.parametrize('repeat', range(REPEATS))
@pytest.mark.parametrize('topic', TOPICS)
def test_an_intruder_mid_run_is_reported_and_changes_nothing(prefix, tmp_path, topic, repeat):
    code, summary = _intruded_run(prefix, tmp_path, topic,
                                  40 + 7 * TOPICS.index(topic) + repeat)
    assert summary['run_id_check'] is True
    assert topic in summary['foreign_writers'], summary['foreign_writers']
    assert code == codes.EXIT_DEGRADED
    assert any(r.startswith('foreign_writers') for r in summary['degraded_reasons'])
    assert summary['simulated_s'] == HORIZON_S
    # Without the run id nothing it wrote was taken: the simulation of the run's links.
    assert summary['reference_check']['equal'], summary['reference_check']
    assert summary['missing_records'] == [0, 0, 0]


#: The tick from which the late rogue writes: 0.3 s of sim time before the horizon.
LATE_ROGUE_TICK = 1170


@pytest.mark.parametrize('topic', ['/tick_done', '/ready'])
def test_an_intruder_in_the_last_ticks_is_reported(prefix, tmp_path, topic):
    """A writer in the last 30 ticks on a topic only the clock reads still reaches the summary."""
    code, summary = _intruded_run(prefix, tmp_path, topic, 60 + (topic == '/ready'),
                                  from_tick=LATE_ROGUE_TICK)
    assert topic in summary['foreign_writers'], summary['foreign_writers']
    assert code == codes.EXIT_DEGRADED
    assert summary['reference_check']['equal'], summary['reference_check']


@pytest.mark.parametrize('repeat', range(REPEATS))
def test_a_peer_that_copies_the_run_id_is_still_reported(prefix, tmp_path, repeat):
    """
    Without a run key, forged samples with the run's id: taken, but the data tells, every time.

    With a key (the spawner's default) they fail their MAC: test_run_key.py.
    """
    topic = '/agent_02/state'
    code, summary = _intruded_run(prefix, tmp_path, topic, 85 + repeat, copy_run_id=True,
                                  spawn_args=['--no-run-key'])
    assert topic in summary['foreign_writers']
    assert summary['foreign_messages'][topic].get('two different messages for one tick or '
                                                  'time', 0) > 0
    assert code == codes.EXIT_DEGRADED


#: Forged messages per second of the flood, and the neighbours' late agent-ticks allowed.
FLOOD_RATE = 5000
FLOOD_LATE_LIMIT = 0.01


def test_a_flood_on_one_agents_topic_leaves_its_neighbours_on_time(prefix, tmp_path):
    """5,000 forged samples/s on /agent_02/state: agent 1, which hears it, stays on time."""
    topic = '/agent_02/state'
    code, summary = _intruded_run(prefix, tmp_path, topic, 88,
                                  rogue_args=['--flood', str(FLOOD_RATE)])
    late = summary['lateness']
    ticks = late['agent_ticks'] / 3
    assert late['late_ticks'][0] / ticks < FLOOD_LATE_LIMIT, late
    assert summary['missing_records'] == [0, 0, 0]
    assert summary['reference_check']['equal'], summary['reference_check']
    assert topic in summary['foreign_writers'] and code == codes.EXIT_DEGRADED
    sent = (tmp_path / 'logs' / 'rogue.log').read_text()
    print(sent.strip().splitlines()[-1] if sent.strip() else 'rogue: no line')
