"""
A run's configuration, as every node of the run must agree on it, and its digest.

A distributed run is right only when every node loaded the same scenario with the same
overrides, seed and mode: a follower given another horizon runs on after the clock has ended,
one given another seed or failure rate computes another link schedule.  Each node flattens
what it loaded with :func:`run_configuration` into ``key -> text`` pairs, and the clock
announces its own; :func:`config_differences` names what differs, so the refusal says which
keys and values (``horizon: clock 5.0, /agent_01/follower 30.0``) instead of a hang.

The parameters themselves, and the mode-dependent defaults of the nodes, are the table of
:mod:`.params`.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any, Dict, List, Mapping, Sequence, Tuple

import numpy as np

from .codes import MAX_SEED
from .digest import sha256
from .errors import ScenarioError
from .params import check_run_mode
from .scenario import MAX_AGENTS, OVERRIDE_ALIASES, Scenario

#: Value text longer than this is carried as a digest of the value (arcs, initial states).
MAX_VALUE_CHARS = 48
#: Hex digits of a digest (of the configuration or of one long value).
DIGEST_CHARS = 16

#: Longest run id, [characters], and the characters it may have (it goes into frame ids).
MAX_RUN_ID_CHARS = 64
RUN_ID_ALPHABET = frozenset('abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-')

#: The configuration's entry of the run key's fingerprint (present only with a key).
RUN_KEY_ENTRY = 'run_key'

#: Dotted scenario keys -> the short names ``--set`` and the node parameters use.
_SHORT_NAMES = {dotted: short for short, dotted in OVERRIDE_ALIASES.items()}


def check_seed(seed: int, where: str = '--seed') -> int:
    """Return ``seed`` if it is in ``0..MAX_SEED`` (ScenarioError naming ``where`` otherwise)."""
    if not 0 <= seed <= MAX_SEED:
        raise ScenarioError(f'{where}: {seed} is outside 0..{MAX_SEED}')
    return seed


def check_run_id(run_id: str, where: str = 'run_id') -> str:
    """
    Return ``run_id`` if it may name a run (ScenarioError naming ``where`` otherwise).

    Empty (no run id: the check is off) or a letter and then up to
    :data:`MAX_RUN_ID_CHARS` - 1 letters, digits, ``_`` and ``-``.  The letter first because
    ROS reads a ``-p run_id:=...`` value as YAML: ``5715286841443482`` would be an integer
    and ``12e4`` a float, and a node declares ``run_id`` a string.
    """
    if run_id and (len(run_id) > MAX_RUN_ID_CHARS or not set(run_id) <= RUN_ID_ALPHABET
                   or not run_id[0].isascii() or not run_id[0].isalpha()):
        raise ScenarioError(f'{where}: {run_id!r} is not a run id (a letter, then at most '
                            f'{MAX_RUN_ID_CHARS - 1} letters, digits, _ and -; empty: no run '
                            'id)')
    return run_id


def _plain(value: Any) -> Any:
    """Return a JSON-able, deterministic form of a configuration value (no callables)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if not callable(getattr(value, f.name))}
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return repr(value)


def _text(value: Any) -> str:
    """Short text of a value: itself, or ``sha256:<digest> (<n> chars)`` when long."""
    if isinstance(value, str):
        text = value
    elif isinstance(value, float):
        text = repr(value)
    else:
        text = json.dumps(value, sort_keys=True, separators=(',', ':'))
    if len(text) <= MAX_VALUE_CHARS:
        return text
    digest = sha256(text.encode()).hexdigest()[:DIGEST_CHARS]
    return f'sha256:{digest} ({len(text)} chars)'


def run_configuration(scenario: Scenario, seed: int, mode: str,
                      run_id: str = '', run_key: str = '') -> Dict[str, str]:
    """
    Flatten what a node of a run loaded into ``key -> text``.

    Parameters
    ----------
    scenario : Scenario
        The scenario as the node loaded it, overrides applied (resolved values: a key left at
        its default and the same value given explicitly are the same configuration).
    seed : int
        The run's seed (link schedule, initial states).
    mode : str
        ``'lockstep'`` or ``'realtime'``.
    run_id : str
        The run's id (empty: none; the nodes then do not check it), which every message of
        the run carries.
    run_key : str
        The fingerprint of the run's key (``core/runkey.py``; empty: no key, and no
        ``run_key`` entry, so a run without a key has the configuration it had before keys).

    Returns
    -------
    dict of str to str
        Scalar settings under their short names (``horizon``, ``failure_rate``, ...) or dotted
        keys; long values (arcs, initial states, a plant's matrices) as digests.

    """
    sections = {
        'simulation': scenario.simulation, 'control': scenario.control,
        'initial': scenario.initial, 'faults': scenario.faults, 'links': scenario.links,
        'plant': scenario.plant,
    }
    config = {'scenario': scenario.name, 'seed': str(int(seed)), 'mode': check_run_mode(mode),
              'run_id': check_run_id(run_id),
              'agents': str(scenario.n_agents),
              'arcs': _text(_plain(scenario.topology.arcs)),
              'observer.C': _text(_plain(scenario.observer_c))}
    for section, value in sections.items():
        plain = _plain(value)
        if section == 'links':
            config['links.model'] = type(value).__name__
        if not isinstance(plain, dict):
            config[section] = _text(plain)
            continue
        for key, item in plain.items():
            dotted = f'{section}.{key}'
            short = _SHORT_NAMES.get(dotted, dotted)
            # The run's own keys win (``mode`` is the clock's; simulation.mode stays dotted).
            config[dotted if short in config else short] = _text(item)
    # A user plant's expression lives in the scenario file, not in the Plant's fields.
    config['plant.definition'] = _text(_plain(scenario.raw.get('plant')))
    if run_key:
        config[RUN_KEY_ENTRY] = run_key
    return config


def config_digest(config: Mapping[str, str]) -> str:
    """Digest of a :func:`run_configuration` (equal configurations, equal digests)."""
    text = json.dumps(dict(config), sort_keys=True, separators=(',', ':'))
    return sha256(text.encode()).hexdigest()[:DIGEST_CHARS]


def config_differences(mine: Mapping[str, str],
                       theirs: Mapping[str, str]) -> List[Tuple[str, str, str]]:
    """``(key, mine, theirs)`` for every key whose value differs (``<absent>`` if missing)."""
    keys = sorted(set(mine) | set(theirs))
    return [(k, mine.get(k, '<absent>'), theirs.get(k, '<absent>')) for k in keys
            if mine.get(k) != theirs.get(k)]


def describe_differences(differences: Sequence[Tuple[str, str, str]], mine_name: str,
                         theirs_name: str) -> str:
    """One line: ``horizon: clock 5.0, /agent_01/follower 30.0; seed: clock 1, ... 2``."""
    return '; '.join(f'{key}: {mine_name} {a}, {theirs_name} {b}'
                     for key, a, b in differences)


# --- announcements: what nodes and the clock tell each other ------------------------------

#: Longest announcement accepted, [characters] (a hostile writer cannot make a node parse
#: more); a 10,000-agent scenario's is about 2 kB, its long values being digests.
MAX_ANNOUNCEMENT_CHARS = 65536
#: Most keys a configuration in an announcement may have.
MAX_CONFIG_KEYS = 512
#: Largest agent id an announcement may name (the scenarios' largest agent count).
MAX_CONFIG_AGENT = MAX_AGENTS


@dataclasses.dataclass(frozen=True)
class Announcement:
    """
    One node's configuration as it tells the run (the clock's is the run's).

    ``instance`` is drawn at random by each process, so a node tells its own clock's
    announcements from those of another clock on the domain; ``refused`` is the clock's
    reason for refusing the run (empty while it is not refused), ``refused_instances`` the
    instances of the nodes it refused (names are the same in two runs, instances are not);
    ``agents`` the agent ids a follower process hosts.
    """

    node: str
    instance: str
    config: Mapping[str, str]
    refused: str = ''
    refused_instances: Tuple[str, ...] = ()
    agents: Tuple[int, ...] = ()

    @property
    def digest(self) -> str:
        """Digest of the announced configuration."""
        return config_digest(self.config)


def encode_announcement(ann: Announcement) -> str:
    """JSON text of an announcement (what travels in a std_msgs/String)."""
    return json.dumps({'node': ann.node, 'instance': ann.instance, 'digest': ann.digest,
                       'config': dict(ann.config), 'refused': ann.refused,
                       'refused_instances': list(ann.refused_instances),
                       'agents': [int(a) for a in ann.agents]}, sort_keys=True)


def decode_announcement(text: str) -> Announcement:
    """
    Parse and check an announcement; ValueError (one line) for anything malformed.

    The digest carried must be that of the configuration carried.
    """
    if len(text) > MAX_ANNOUNCEMENT_CHARS:
        raise ValueError(f'announcement of {len(text)} characters (at most '
                         f'{MAX_ANNOUNCEMENT_CHARS})')
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise ValueError(f'announcement is not JSON: {exc}') from None
    if not isinstance(data, dict):
        raise ValueError('announcement is not a JSON object')
    config = data.get('config')
    if (not isinstance(config, dict) or len(config) > MAX_CONFIG_KEYS
            or not all(isinstance(k, str) and isinstance(v, str) for k, v in config.items())):
        raise ValueError('announcement: config is not a mapping of text to text')
    fields = {k: data.get(k, '') for k in ('node', 'instance', 'refused', 'digest')}
    if not all(isinstance(v, str) for v in fields.values()) or not fields['node']:
        raise ValueError('announcement: node, instance, refused and digest must be text')
    refused_instances = data.get('refused_instances', [])
    if not isinstance(refused_instances, list) or not all(
            isinstance(n, str) for n in refused_instances):
        raise ValueError('announcement: refused_instances is not a list of text')
    agents = data.get('agents', [])
    if not isinstance(agents, list) or not all(
            isinstance(a, int) and not isinstance(a, bool) and 0 < a <= MAX_CONFIG_AGENT
            for a in agents):
        raise ValueError('announcement: agents is not a list of agent ids')
    ann = Announcement(fields['node'], fields['instance'], config, fields['refused'],
                       tuple(refused_instances), tuple(agents))
    if fields['digest'] != ann.digest:
        raise ValueError('announcement: its digest is not that of its configuration')
    return ann
