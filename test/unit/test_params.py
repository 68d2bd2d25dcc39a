"""The table of run parameters: the document, the spawner's options, one channel per knob."""

import json
from pathlib import Path

from mas_sync_ros.core import scenario as scenario_module
from mas_sync_ros.core.params import (EVERY_NODE, flagged, node_parameters, RUN_PARAMETERS,
                                      scenario_sets, with_table)
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.spawner import cli as spawn, plan
import pytest

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[2]


def test_the_document_shows_the_table_as_it_is():
    text = (REPO / 'docs' / 'architecture.md').read_text()
    assert with_table(text) == text, 'run python3 scripts/parameter_table.py'
    for p in RUN_PARAMETERS:
        assert f'| `{p.name}` |' in text


def test_every_default_is_declarable_and_every_node_declares_a_name_once():
    for p in RUN_PARAMETERS:
        assert isinstance(p.default, p.kind), p.name
        span = p.declared_range()
        if span is not None:
            assert span[0] <= p.default <= span[1], p.name
        if p.choices and p.key is None:
            assert p.default in p.choices, p.name
    for node in EVERY_NODE:
        names = [p.name for p in node_parameters(node)]
        assert len(names) == len(set(names)), node
        assert {'scenario', 'seed', 'mode', 'run_id'} <= set(names)


def test_each_flag_sets_its_parameter_and_its_range_is_the_spawners():
    parser = spawn.build_parser()
    for p in flagged():
        value = p.choices[-1] if p.choices else ('r1' if p.kind is str else p.kind(p.high))
        args = parser.parse_args([p.flag, str(value)])
        assert getattr(args, p.name) == value, p.flag
        assert spawn.argument_error(args) is None, p.flag
        if p.low is not None:
            below = p.kind(p.low) if p.above else p.kind(p.low) - 1
            args = parser.parse_args([f'{p.flag}={below}'])
            assert spawn.argument_error(args) == (
                f'{p.flag}: {below if p.kind is int else f"{below:g}"} is out of range: '
                f'give {p.legal()}')


#: A value of every parameter with a scenario key, and what the loaded scenario then holds.
KEYED = {'horizon': (2.5, lambda sc: sc.simulation.horizon),
         'protocol': ('hybrid', lambda sc: sc.control.protocol),
         'max_delay_ticks': (2, lambda sc: sc.simulation.max_delay_ticks),
         'agents': (40, lambda sc: sc.n_agents),
         'gain': ('fixed', lambda sc: sc.control.gain),
         'control_period': (0.025, lambda sc: sc.simulation.control_period)}


def test_each_parameter_with_a_scenario_key_overrides_it_and_its_default_keeps_it():
    assert set(KEYED) == {p.name for p in RUN_PARAMETERS if p.key is not None}
    base = load_scenario('clustered_manipulators')
    assert scenario_sets({p.name: p.default for p in RUN_PARAMETERS if p.key}, 'lockstep') == []
    for name, (value, read) in KEYED.items():
        assert read(base) != value
        sc = load_scenario('clustered_manipulators', scenario_sets({name: value}, 'lockstep'))
        assert read(sc) == value, name
    # -1 in realtime: a tick of input delay (the gain cap is computed for it).
    realtime = load_scenario('clustered_manipulators', scenario_sets({}, 'realtime'))
    assert realtime.simulation.max_delay_ticks == 1


def test_a_scenario_key_without_a_flag_reaches_the_nodes_in_the_scenario_file(tmp_path,
                                                                              monkeypatch):
    # control_period had two channels (--set into the file, and RunConfig -> -p); one now.
    reads = []
    read_source = scenario_module._read_source
    monkeypatch.setattr(scenario_module, '_read_source',
                        lambda *a: reads.append(a) or read_source(*a))
    args = spawn.build_parser().parse_args(
        ['--scenario', 'clustered_manipulators', '--agents', '12', '--set',
         'control_period=0.025', '--prefix', '/p', '--out', str(tmp_path / 'run')])
    config = spawn.prepare(args)
    assert len(reads) == 1  # the scenario is read once per spawn
    argv = [arg for _, cmd in plan.node_commands(config) for arg in cmd]
    assert not [a for a in argv if a.startswith('control_period:=')]
    assert 'agents:=12' in argv
    assert 'control_period: 0.025' in (tmp_path / 'run' / 'scenario.yaml').read_text()
    # What the spawner made of the one read is what the nodes load (file and -p sets).
    loaded = plan.node_scenario(config)
    fresh = plan.node_scenario(plan.RunConfig(**{
        f: getattr(config, f) for f in ('prefix', 'scenario', 'n_agents', 'out', 'domain_id',
                                        'agents', 'seed', 'mode')}))
    assert loaded.simulation.control_period == 0.025 and loaded.n_agents == 12
    assert (loaded.simulation, loaded.control, loaded.n_agents) == (
        fresh.simulation, fresh.control, fresh.n_agents)
    assert json.dumps(loaded.topology.arcs.tolist()) == json.dumps(
        fresh.topology.arcs.tolist())
