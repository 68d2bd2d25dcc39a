"""
A scenario's gain design and gain cap, shared by the simulator and the agents, with a cache.

:func:`scenario_design` and :func:`resolve_gain_cap` are what the centralized simulator and
one follower both derive from a scenario.  The design (``K``, ``P``, ``calK`` from LQR and
Lyapunov equations) and the zero-order-hold critical gain ``g_crit`` (from ``expm``) need
scipy; a follower process needs them only once, at start-up, and should not carry scipy's
~50 MB for the rest of the run.  :func:`sampled_design` therefore keeps them in a small JSON
file per design in a cache directory (:func:`cache_dir`), written atomically (a temporary
file, then a rename), and imports scipy only on a miss; the spawner fills the cache
(:func:`warm_cache`) before it starts the nodes.

The cache key (:func:`design_key`) hashes everything the cached quantities depend on: the
plant's ``A`` and ``B`` (``f`` plays no part in them), ``k_star``, the observer's ``C``, the
control period and ``max_delay_ticks`` (the delay ``g_crit`` is computed for), the source
of this module and of :mod:`~mas_sync_ros.core.gains` (so a
change of the design code invalidates every entry), the numpy and scipy versions and
:data:`FORMAT_VERSION`.  The gain cap is not cached: it is numpy arithmetic on ``g_crit``
and the topology (:func:`gain_cap_from`), computed afresh, so the topology and the
``gain_cap`` setting are not part of the key.  Floats are written with ``repr`` and read
back bit for bit, so a cached design equals a freshly computed one exactly; a file that
does not parse, holds another key or has wrong shapes or non-finite entries is ignored and
recomputed.
"""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path
from typing import NamedTuple, Optional, Tuple, Union

import numpy as np

from .digest import sha256 as _sha256
from .files import replace_text
from .gains import design_gains, design_observer_gains, GainDesign, ObserverDesign
from .gains import zoh_critical_gain, zoh_gain_cap
from .scenario import Scenario

Design = Union[GainDesign, ObserverDesign]

#: Version of the cache file format and key; bump it when either changes.
FORMAT_VERSION = 1
#: Environment variable that overrides the cache directory.
CACHE_ENV = 'MAS_SYNC_CACHE_DIR'
#: Sub-directory of ``$XDG_CACHE_HOME`` (or ``~/.cache``) used by default.
CACHE_SUBDIR = 'mas_sync_ros'
#: Sources whose text is part of the key: the code that computes what is cached.
_KEY_SOURCES = ('gains.py', 'design.py')


def scenario_design(scenario: Scenario) -> Design:
    """Return the gains: the control law's, or the observer's when ``observer.C`` is set."""
    if scenario.observer_c is not None:
        return design_observer_gains(scenario.plant, scenario.observer_c,
                                     k_star=scenario.control.k_star)
    return design_gains(scenario.plant, k_star=scenario.control.k_star)


def gain_cap_from(scenario: Scenario, g_crit: Optional[float],
                  mode: str) -> Optional[np.ndarray]:
    """
    Cap on the total coupling gain per agent, shape (N,), from the ZOH critical gain.

    Parameters
    ----------
    scenario : Scenario
        Its ``control.gain_cap`` (``'auto'``, ``'none'`` or a number) and topology decide.
    g_crit : float or None
        :func:`~mas_sync_ros.core.gains.zoh_critical_gain` (``None`` in continuous mode).
    mode : str
        ``'sampled'`` or ``'continuous'`` (``'auto'`` caps sampled runs only).

    """
    cap_cfg = scenario.control.gain_cap
    if cap_cfg == 'none' or (cap_cfg == 'auto' and mode == 'continuous'):
        return None
    if cap_cfg == 'auto':
        if not np.isfinite(g_crit):
            return None
        return zoh_gain_cap(scenario.topology, g_crit)
    return np.full(scenario.n_agents, float(cap_cfg))


def resolve_gain_cap(scenario: Scenario, design: Design,
                     mode: str) -> Tuple[Optional[np.ndarray], Optional[float]]:
    """Return the cap on the total coupling gain and the ZOH critical gain it derives from."""
    g_crit = None
    if mode == 'sampled':
        g_crit = zoh_critical_gain(scenario.plant, design, scenario.simulation.control_period,
                                   scenario.simulation.max_delay_ticks)
    return gain_cap_from(scenario, g_crit, mode), g_crit


class SampledDesign(NamedTuple):
    """What a sampled run derives from a scenario: the gains, the cap and ``g_crit``."""

    design: Design
    gain_cap: Optional[np.ndarray]
    g_crit: float


# --- the cache ------------------------------------------------------------------------------

def cache_dir() -> Path:
    """``$MAS_SYNC_CACHE_DIR``, else ``$XDG_CACHE_HOME/mas_sync_ros``, else ``~/.cache/...``."""
    explicit = os.environ.get(CACHE_ENV)
    if explicit:
        return Path(explicit)
    xdg = os.environ.get('XDG_CACHE_HOME')
    return Path(xdg if xdg else Path.home() / '.cache') / CACHE_SUBDIR


def _scipy_version() -> str:
    """Text of scipy's ``version.py``, read without importing scipy (empty if absent)."""
    try:
        spec = importlib.util.find_spec('scipy')
        if spec is None or spec.origin is None:
            return ''
        return (Path(spec.origin).parent / 'version.py').read_text()
    except (OSError, ImportError, ValueError):
        return ''


def _code_text() -> bytes:
    """Source of the modules that compute what is cached (their paths if unreadable)."""
    here = Path(__file__).resolve().parent
    parts = []
    for name in _KEY_SOURCES:
        try:
            parts.append((here / name).read_bytes())
        except OSError:
            parts.append(str(here / name).encode())
    return b'\0'.join(parts)


def _array_bytes(a: Optional[np.ndarray]) -> bytes:
    if a is None:
        return b'none'
    a = np.ascontiguousarray(a, dtype='<f8')
    return repr(a.shape).encode() + a.tobytes()


def design_key(scenario: Scenario) -> str:
    """Hex SHA-256 of everything :func:`sampled_design`'s cached quantities depend on."""
    h = _sha256()
    c = scenario.observer_c
    parts = (
        ('format', str(FORMAT_VERSION).encode()),
        ('A', _array_bytes(scenario.plant.A)),
        ('B', _array_bytes(scenario.plant.B)),
        ('k_star', float(scenario.control.k_star).hex().encode()),
        ('C', _array_bytes(None if c is None else np.atleast_2d(c))),
        ('control_period', float(scenario.simulation.control_period).hex().encode()),
        ('max_delay_ticks', str(int(scenario.simulation.max_delay_ticks)).encode()),
        ('code', _sha256(_code_text()).digest()),
        ('numpy', np.__version__.encode()),
        ('scipy', _scipy_version().encode()),
    )
    for label, data in parts:
        h.update(label.encode() + b'\0' + len(data).to_bytes(8, 'little') + data)
    return h.hexdigest()


def cache_path(scenario: Scenario, directory: Optional[Path] = None) -> Path:
    """File of this scenario's design in ``directory`` (default :func:`cache_dir`)."""
    return Path(cache_dir() if directory is None else directory) / \
        f'design-{design_key(scenario)}.json'


def _to_record(key: str, design: Design, g_crit: float) -> dict:
    observer = isinstance(design, ObserverDesign)
    return {
        'format': FORMAT_VERSION, 'key': key, 'kind': 'observer' if observer else 'control',
        'K': design.K.tolist(), 'P': design.P.tolist(), 'calK': design.calK.tolist(),
        'C': design.C.tolist() if observer else None, 'k_star': float(design.k_star),
        'g_crit': float(g_crit),
    }


def _finite_array(value: object, shape: Tuple[int, int]) -> np.ndarray:
    a = np.array(value, dtype=float)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise ValueError(f'expected {shape} finite numbers')
    return a


def _from_record(record: object, key: str, scenario: Scenario) -> Tuple[Design, float]:
    """Rebuild ``(design, g_crit)`` from a parsed file; ValueError if it does not fit."""
    if not isinstance(record, dict) or record.get('format') != FORMAT_VERSION or \
            record.get('key') != key:
        raise ValueError('another format or key')
    plant = scenario.plant
    n, m = plant.n, plant.m
    k_star = float(record['k_star'])
    if k_star != float(scenario.control.k_star):
        raise ValueError('another k_star')
    g_crit = float(record['g_crit'])
    if not g_crit > 0:  # NaN fails too; +inf means no upper limit
        raise ValueError('g_crit must be positive')
    P = _finite_array(record['P'], (n, n))
    if scenario.observer_c is None:
        if record.get('kind') != 'control':
            raise ValueError('not a control design')
        design = GainDesign(K=_finite_array(record['K'], (m, n)), P=P,
                            calK=_finite_array(record['calK'], (m, n)), k_star=k_star)
    else:
        c = np.atleast_2d(np.asarray(scenario.observer_c, dtype=float))
        p = c.shape[0]
        if record.get('kind') != 'observer' or \
                not np.array_equal(_finite_array(record['C'], c.shape), c):
            raise ValueError('not this observer design')
        design = ObserverDesign(K=_finite_array(record['K'], (n, p)), P=P,
                                calK=_finite_array(record['calK'], (n, p)), k_star=k_star,
                                C=c)
    return design, g_crit


def load_cached(scenario: Scenario,
                directory: Optional[Path] = None) -> Optional[Tuple[Design, float]]:
    """``(design, g_crit)`` from the cache, or None if absent, unreadable or not valid."""
    path = cache_path(scenario, directory)
    try:
        record = json.loads(path.read_text())
        return _from_record(record, path.stem[len('design-'):], scenario)
    except (OSError, ValueError, TypeError, KeyError, OverflowError):
        return None


def store(scenario: Scenario, design: Design, g_crit: float,
          directory: Optional[Path] = None) -> Optional[Path]:
    """
    Write ``(design, g_crit)`` to the cache atomically; the file, or None if it cannot.

    A reader sees the old file, the new one or none, never a half-written one
    (:func:`~.files.replace_text`).  An unwritable directory is not an error: the next
    process computes the design itself.
    """
    path = cache_path(scenario, directory)
    text = json.dumps(_to_record(path.stem[len('design-'):], design, g_crit))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return replace_text(path, text)
    except OSError:
        return None


def compute_sampled_design(scenario: Scenario) -> SampledDesign:
    """Compute design, cap and ``g_crit`` for sampled mode without the cache (imports scipy)."""
    design = scenario_design(scenario)
    cap, g_crit = resolve_gain_cap(scenario, design, 'sampled')
    return SampledDesign(design, cap, g_crit)


def sampled_design(scenario: Scenario, use_cache: bool = True,
                   directory: Optional[Path] = None) -> SampledDesign:
    """
    Design, per-agent gain cap and ``g_crit`` of a scenario in sampled mode.

    Equal, bit for bit, to :func:`scenario_design` followed by :func:`resolve_gain_cap` with
    ``mode='sampled'``.  With ``use_cache`` the design and ``g_crit`` come from the cache when
    a valid entry exists (scipy is then not imported); otherwise they are computed and
    stored.

    Raises
    ------
    ValueError
        As :func:`scenario_design` and :func:`~mas_sync_ros.core.gains.zoh_critical_gain`.

    """
    if use_cache:
        hit = load_cached(scenario, directory)
        if hit is not None:
            design, g_crit = hit
            return SampledDesign(design, gain_cap_from(scenario, g_crit, 'sampled'), g_crit)
    result = compute_sampled_design(scenario)
    if use_cache:
        store(scenario, result.design, result.g_crit, directory)
    return result


def warm_cache(scenario: Scenario, directory: Optional[Path] = None) -> Optional[Path]:
    """
    Make sure the cache holds this scenario's design (what the spawner does before a run).

    Returns the cache file, or None if it could not be written.
    """
    sampled_design(scenario, directory=directory)
    path = cache_path(scenario, directory)
    return path if path.is_file() else None
