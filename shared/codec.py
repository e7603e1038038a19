"""The one module that encodes and decodes what crosses Zenoh: JSON objects, UTF-8.

Requests and replies are JSON objects. A reply is ``{"ok": true, ...}`` or
``{"ok": false, "error": "<one line>"}``; :func:`decode_reply` turns the
latter into a :class:`RemoteError`. Payload sizes are bounded on both sides.
"""

from __future__ import annotations

import json
import math
from typing import Any

from .errors import AuvrigError, clip

MAX_REQUEST_BYTES = 2 << 20   # a model file (1 MiB) plus JSON escaping
MAX_REPLY_BYTES = 8 << 20


class RemoteError(AuvrigError):
    """The target refused a request; the message is the target's one line."""


class CodecError(AuvrigError):
    """A payload is not a JSON object, or is too large."""


def _clean(obj):
    # JSON has no NaN or inf: send null instead, so every peer can parse it.
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if hasattr(obj, "tolist"):
        return _clean(obj.tolist())
    return obj


def encode(obj: dict[str, Any]) -> bytes:
    return json.dumps(_clean(obj), separators=(",", ":"), allow_nan=False).encode()


def decode(data: bytes | None, limit: int = MAX_REQUEST_BYTES) -> dict[str, Any]:
    """Parse a JSON object; empty payloads are ``{}``. Raises CodecError."""
    if not data:
        return {}
    if len(data) > limit:
        raise CodecError(f"payload of {len(data)} bytes exceeds the limit of {limit}")
    try:
        obj = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise CodecError(f"payload is not JSON ({type(exc).__name__})") from None
    if not isinstance(obj, dict):
        raise CodecError("payload must be a JSON object")
    return obj


def ok(**fields) -> bytes:
    return encode({"ok": True, **fields})


def error(message: str) -> bytes:
    return encode({"ok": False, "error": " ".join(str(message).split())})


def decode_reply(data: bytes | None) -> dict[str, Any]:
    return _accepted(decode(data, MAX_REPLY_BYTES))


def _accepted(obj: dict[str, Any]) -> dict[str, Any]:
    """A reply object that says ``ok``; else the target's error as RemoteError: one line
    of a sane length, whatever a peer sent."""
    if obj.get("ok") is not True:
        why = obj.get("error")
        raise RemoteError(clip(" ".join(why.split())) if isinstance(why, str) and why.strip()
                          else "malformed reply (neither ok nor an error line)")
    return obj


def pack_blob(meta: dict[str, Any], data: bytes) -> bytes:
    """A JSON header and raw bytes in one payload: ``len(header) (4 bytes BE) | header | data``.

    Used for log chunks, so bulk data crosses Zenoh without base64.
    """
    head = encode(meta)
    return len(head).to_bytes(4, "big") + head + data


def unpack_blob(payload: bytes) -> tuple[dict[str, Any], bytes]:
    """Inverse of :func:`pack_blob`; raises RemoteError when the header says ``ok: false``."""
    if len(payload) < 4:
        raise CodecError("truncated blob")
    n = int.from_bytes(payload[:4], "big")
    if n > len(payload) - 4:
        raise CodecError("truncated blob header")
    return _accepted(decode(payload[4:4 + n], MAX_REPLY_BYTES)), payload[4 + n:]
