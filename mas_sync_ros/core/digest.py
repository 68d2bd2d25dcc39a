"""
SHA-256 without OpenSSL: the digests of the design cache key and of a run's configuration.

``hashlib`` loads OpenSSL's libcrypto when imported, about 3.6 MB resident in every node
process (measured on Python 3.11 here), for the one or two digests a node computes at
start-up.  CPython's own implementation (``_sha2`` from 3.12, ``_sha256`` before) gives the
same digest; ``hashlib``'s is the fallback where neither exists.
"""

try:
    from _sha2 import sha256
except ImportError:  # pragma: no cover - depends on the Python version
    try:
        from _sha256 import sha256
    except ImportError:
        from hashlib import sha256

__all__ = ['sha256']
