"""
Why a run is degraded: each reason a typed value, its kind, with its text.

A :class:`Reason` is the line ``summary.json`` ``degraded_reasons``, the verdict line and
``/diagnostics`` show (``missing_records: 4 agent-records missing (agent 2: 4)``), and it
knows its kind (:data:`MISSING_RECORDS`), so code asks ``reason.kind`` instead of matching
the text's prefix.  It is a ``str``: it is written to JSON and joined into lines as the text,
and a summary read back gives its kinds again (:meth:`Reason.parse`).
"""

from __future__ import annotations

from typing import Optional

#: The kinds of the summary's degradation reasons (core/metrics.py ``degradation``).
MISSING_RECORDS = 'missing_records'
LATENESS = 'lateness'
FOREIGN_WRITERS = 'foreign_writers'
LINKS_SILENT = 'links_silent'
REJECTED_MESSAGES = 'rejected_messages'
STOPPED_EARLY = 'stopped early'
DIVERGED = 'diverged'
REFERENCE_CHECK = 'reference_check'
PLANT_SILENT = 'plant_silent'
PLANT_REFUSED = 'plant_refused'
PLANT_LATE = 'plant_late'
REASON_KINDS = (MISSING_RECORDS, LATENESS, FOREIGN_WRITERS, LINKS_SILENT, REJECTED_MESSAGES,
                STOPPED_EARLY, DIVERGED, REFERENCE_CHECK, PLANT_SILENT, PLANT_REFUSED,
                PLANT_LATE)
#: Between a reason's kind and its details.
KIND_SEPARATOR = ': '


class Reason(str):
    """
    One degradation reason: the text ``<kind>: <details>``, which knows its kind.

    Parameters
    ----------
    kind : str
        One of :data:`REASON_KINDS`.
    detail : str
        What was found, with its counts.

    """

    kind: str

    def __new__(cls, kind: str, detail: str) -> 'Reason':
        """Make the reason of ``kind`` (ValueError for a kind not in REASON_KINDS)."""
        if kind not in REASON_KINDS:
            raise ValueError(f'{kind!r} is not a degradation reason kind {REASON_KINDS}')
        reason = super().__new__(cls, f'{kind}{KIND_SEPARATOR}{detail}')
        reason.kind = kind
        return reason

    @property
    def detail(self) -> str:
        """Return what was found (the text after the kind)."""
        return self[len(self.kind) + len(KIND_SEPARATOR):]

    @classmethod
    def parse(cls, text: str) -> Optional['Reason']:
        """Return the reason a text shows (a summary read back); None if it has no kind."""
        kind, sep, detail = str(text).partition(KIND_SEPARATOR)
        return cls(kind, detail) if sep and kind in REASON_KINDS else None
