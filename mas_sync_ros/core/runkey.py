"""
A run's key: who may write on its topics, proven by a keyed MAC in every control message.

The run id (``core/configdigest.py``) travels in clear, so any process on the domain that reads
one message can write with it.  A run key is a secret of at least :data:`MIN_KEY_BYTES`
random bytes in a file only its owner can read (``run_key_file`` on every node; the spawner
makes one per run); each message the control depends on carries a BLAKE2b MAC (keyed mode,
RFC 7693, CPython's own ``_blake2``: no OpenSSL) of its exact bytes, bound to its channel
(the topic) and the run id.  A message whose MAC does not verify is dropped before the core.
What the key never is: a parameter value, a topic's content, a log line; only its
:attr:`RunKey.fingerprint` is shown (and is part of the configuration digest, so that nodes
with different keys refuse each other at start-up).

Replay: the bytes a MAC covers hold the message's tick or time (a sample's ``tick`` field,
a header's stamp), so a genuine message cannot be moved to another tick, topic or run; an
unchanged old one is refused by the core as stale, as any old sample is.
"""

from __future__ import annotations

import os
from pathlib import Path
import stat
from typing import Dict, Optional, Tuple

# CPython's own BLAKE2b and constant-time comparison (what hashlib.blake2b and
# hmac.compare_digest are): importing hashlib or hmac would load OpenSSL's libcrypto into
# every node process (test_footprint.py).
try:
    from _blake2 import blake2b
except ImportError:  # pragma: no cover - CPython always builds _blake2
    from hashlib import blake2b
try:
    from _operator import _compare_digest as compare_digest
except ImportError:  # pragma: no cover - as above
    from hmac import compare_digest

from .errors import ConfigurationError

#: Fewest bytes a key file may hold: 256 bits of secret when they are random.
MIN_KEY_BYTES = 32
#: Most bytes read from a key file (a key file is small; anything larger is not one).
MAX_KEY_BYTES = 4096
#: Bytes of a MAC (128 bits: a forger's chance per message is 2**-128).
MAC_BYTES = 16
#: Hex digits of a MAC as it travels in a message's text (frame id, string).
MAC_HEX = 2 * MAC_BYTES
#: Hex digits of a key's fingerprint (64 bits: enough to tell two keys apart, nothing more).
FINGERPRINT_HEX = 16
#: BLAKE2b personalisations (at most 16 bytes): the MAC key, the fingerprint and the MACs
#: are three different functions of the file's bytes, so a fingerprint tells nothing of the
#: key the MACs use.
_PERSON_KEY = b'mas_sync key'
_PERSON_FINGERPRINT = b'mas_sync fp'
_PERSON_MAC = b'mas_sync mac'
#: Permission bits a key file may not have: any access by the group or others.
_OTHERS_BITS = stat.S_IRWXG | stat.S_IRWXO


class RunKeyError(ConfigurationError):
    """A key file is refused; the message starts with ``run_key_file:`` and names the file."""


class RunKey:
    """
    A run's secret, as loaded from its file; MAC channels bound to a topic and a run.

    Never printed: ``repr`` and ``str`` show the fingerprint only.
    """

    __slots__ = ('fingerprint', '_base', '_channels')

    def __init__(self, secret: bytes) -> None:
        if len(secret) < MIN_KEY_BYTES:
            raise RunKeyError(f'run_key_file: a key has at least {MIN_KEY_BYTES} bytes, '
                              f'not {len(secret)}')
        mac_key = blake2b(secret, digest_size=64, person=_PERSON_KEY).digest()
        #: Short public name of the key: equal keys, equal fingerprints.
        self.fingerprint = blake2b(secret, digest_size=FINGERPRINT_HEX // 2,
                                   person=_PERSON_FINGERPRINT).hexdigest()
        self._base = blake2b(key=mac_key, digest_size=MAC_BYTES, person=_PERSON_MAC)
        self._channels: Dict[Tuple[str, str], MacChannel] = {}

    def __repr__(self) -> str:
        return f'RunKey(fingerprint={self.fingerprint})'

    __str__ = __repr__

    def channel(self, topic: str, run_id: str = '') -> MacChannel:
        """Return the MACs of messages on ``topic`` of run ``run_id`` (one object per pair)."""
        key = (topic, run_id)
        found = self._channels.get(key)
        if found is None:
            state = self._base.copy()
            # Length-prefixed, so that no two (topic, run id) pairs feed the same bytes.
            for part in (topic.encode(), run_id.encode()):
                state.update(len(part).to_bytes(4, 'little') + part)
            found = self._channels[key] = MacChannel(topic, state)
        return found


class MacChannel:
    """The MAC of the messages of one topic of one run (a keyed BLAKE2b state, copied per use)."""

    __slots__ = ('topic', '_state')

    def __init__(self, topic: str, state) -> None:
        self.topic = topic
        self._state = state

    def tag(self, *chunks: bytes) -> bytes:
        """
        Return the :data:`MAC_BYTES`-byte MAC of the concatenation of ``chunks``.

        Parameters
        ----------
        *chunks : bytes
            The message's bytes around the MAC's own place, in order (the place's position
            is fixed by bytes inside the chunks, a length field, so no two messages give
            the same concatenation).

        """
        state = self._state.copy()
        for chunk in chunks:
            state.update(chunk)
        return state.digest()

    def hex_tag(self, *chunks: bytes) -> bytes:
        """:meth:`tag` as :data:`MAC_HEX` lowercase ASCII hex digits."""
        state = self._state.copy()
        for chunk in chunks:
            state.update(chunk)
        return state.hexdigest().encode()

    def check_hex(self, hex_tag: bytes, *chunks: bytes) -> bool:
        """Whether ``hex_tag`` (ASCII hex, as :meth:`hex_tag` writes it) is the chunks' MAC."""
        return compare_digest(self.hex_tag(*chunks), bytes(hex_tag))


#: Between a text and the MAC appended to it (in frame ids and strings): no run id, frame or
#: node name has it.
MAC_SEPARATOR = '#'


def sign_text(channel: MacChannel, text: str) -> str:
    """Return ``text`` with its MAC appended: ``<text>#<hex MAC>``."""
    return f'{text}{MAC_SEPARATOR}{channel.hex_tag(text.encode()).decode()}'


def open_text(channel: MacChannel, signed: str) -> Optional[str]:
    """Return the text of a :func:`sign_text` string if its MAC verifies, else None."""
    text, sep, mac = signed.rpartition(MAC_SEPARATOR)
    if not sep or len(mac) != MAC_HEX or not mac.isascii():
        return None
    return text if channel.check_hex(mac.encode(), text.encode()) else None


#: The MAC's member of a signed JSON object, as :func:`sign_json` appends it.
_JSON_MAC_HEAD = ', "mac": "'
_JSON_MAC_TAIL = '"}'


def sign_json(channel: MacChannel, text: str) -> str:
    """
    Return the JSON object ``text`` with its MAC as a last member ``"mac"``.

    ``text`` is a JSON object's text (it ends with ``}``, and has no ``"mac"`` member); the
    result is still JSON, and :func:`open_json` gives ``text`` back byte for byte.
    """
    if not text.endswith('}') or text == '{}':
        raise ValueError('sign_json signs a non-empty JSON object')
    return f'{text[:-1]}{_JSON_MAC_HEAD}{channel.hex_tag(text.encode()).decode()}' \
        f'{_JSON_MAC_TAIL}'


def open_json(channel: MacChannel, signed: str) -> Optional[str]:
    """Return the JSON text a :func:`sign_json` string signs if its MAC verifies, else None."""
    n = len(_JSON_MAC_HEAD) + MAC_HEX + len(_JSON_MAC_TAIL)
    if len(signed) <= n or not signed.endswith(_JSON_MAC_TAIL) or \
            not signed.startswith(_JSON_MAC_HEAD, len(signed) - n):
        return None
    text = signed[:-n] + '}'
    mac = signed[len(signed) - n + len(_JSON_MAC_HEAD):-len(_JSON_MAC_TAIL)]
    if not mac.isascii():
        return None
    return text if channel.check_hex(mac.encode(), text.encode()) else None


def load_run_key(path: str) -> RunKey:
    """
    Read a run's key from the file ``path``; refuse a file that cannot keep a secret.

    Raises
    ------
    RunKeyError
        One line naming the file: missing, not a regular file, unreadable, readable or
        writable by the group or others (``chmod 600``), shorter than
        :data:`MIN_KEY_BYTES` or longer than :data:`MAX_KEY_BYTES`.

    """
    where = f'run_key_file: {path}'
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        raise RunKeyError(f'{where}: no such file (make one: (umask 077; head -c 32 '
                          '/dev/urandom > FILE))') from None
    except PermissionError:
        raise RunKeyError(f'{where}: not readable by this user') from None
    except OSError as exc:
        raise RunKeyError(f'{where}: cannot be opened: {exc.strerror}') from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise RunKeyError(f'{where}: not a regular file')
        if info.st_mode & _OTHERS_BITS:
            raise RunKeyError(f'{where}: mode {stat.S_IMODE(info.st_mode):04o} lets the group '
                              'or others at the key; chmod 600 it')
        try:
            secret = os.read(fd, MAX_KEY_BYTES + 1)
        except OSError as exc:
            raise RunKeyError(f'{where}: cannot be read: {exc.strerror}') from None
    finally:
        os.close(fd)
    if len(secret) < MIN_KEY_BYTES:
        raise RunKeyError(f'{where}: {len(secret)} bytes, a key has at least {MIN_KEY_BYTES}')
    if len(secret) > MAX_KEY_BYTES:
        raise RunKeyError(f'{where}: more than {MAX_KEY_BYTES} bytes, not a key file')
    return RunKey(secret)


def optional_run_key(path: str) -> Optional[RunKey]:
    """:func:`load_run_key` of ``path``; None for an empty path (no key: the MACs are off)."""
    return load_run_key(path) if path else None


def write_run_key(path: Path) -> RunKey:
    """
    Make a new key file at ``path`` (mode 0600, created exclusively) and return its key.

    Raises
    ------
    RunKeyError
        The file exists already, or cannot be created.

    """
    secret = os.urandom(MIN_KEY_BYTES)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise RunKeyError(f'run_key_file: {path} exists already') from None
    except OSError as exc:
        raise RunKeyError(f'run_key_file: {path}: cannot be created: {exc.strerror}') from None
    try:
        os.fchmod(fd, 0o600)  # whatever the umask left
        os.write(fd, secret)
    finally:
        os.close(fd)
    return RunKey(secret)
