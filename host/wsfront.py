"""A small WebSocket front end: checks a handshake's ``Origin``, then relays bytes.

The Foxglove SDK's server takes any WebSocket handshake and offers no hook to
refuse one, so the bridge puts this in front of it: the SDK listens on a private
loopback port, the front end on the user's host and port. Per connection it reads
the HTTP upgrade request (at most ``MAX_HEAD_BYTES``, within ``HEAD_TIMEOUT_S``),
answers a refused Origin with an HTTP 403 before any WebSocket frame, and
otherwise passes the request on and relays bytes both ways until either side closes.

Subprotocols: the SDK's server speaks ``foxglove.sdk.v1`` alone, while clients of
@foxglove/ws-protocol (0.8.0 and older Foxglove apps) offer only
``foxglove.websocket.v1``, whose messages are the same. A handshake that offers the
old name and not the new is passed on offering the new one, and the server's
answer is given back naming the old one the client asked for (the accept key does
not depend on it); every other handshake is passed on unchanged.

Origins: a handshake without one is a program (node, Python, the CLI), which a
web page cannot be; browsers always send one. Allowed by default are Foxglove's
own app origins (``DEFAULT_ORIGINS``); every other Origin, ``null`` included
(sandboxed frames and opaque origins of any site), is refused unless allowed.
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime
import ipaddress
import os
import re
import ssl
import threading
from collections.abc import Callable, Iterable

from auvrig.shared.errors import AuvrigError

#: Foxglove's web app, and its desktop app (served from file:// URLs, which
#: Chromium sends as the Origin ``file://``; older builds send none at all)
DEFAULT_ORIGINS = ("https://app.foxglove.dev", "file://")
#: the largest HTTP upgrade request read (bytes); larger ones get a 431
MAX_HEAD_BYTES = 16 * 1024
#: the time a client has to send its whole upgrade request (s)
HEAD_TIMEOUT_S = 5.0
#: open connections at once; more get a 503 (each holds two sockets)
MAX_CONNECTIONS = 64
#: relay chunk size (bytes)
CHUNK_BYTES = 64 * 1024

_ORIGIN = re.compile(r"(https?)://[a-z0-9.\-\[\]:]+", re.IGNORECASE)
#: the subprotocol the SDK's server speaks, and the older name of the same messages
SDK_PROTOCOL, OLD_PROTOCOL = b"foxglove.sdk.v1", b"foxglove.websocket.v1"


def header_values(head: bytes, field: bytes) -> list[bytes]:
    """The values of every ``field`` header (lower case) of an HTTP request head, in
    order, each stripped."""
    out = []
    for line in head.split(b"\r\n")[1:]:
        name, sep, value = line.partition(b":")
        if sep and name.strip().lower() == field:
            out.append(value.strip())
    return out


def offered_protocols(head: bytes) -> list[bytes]:
    """The subprotocols a handshake offers (every ``Sec-WebSocket-Protocol`` header)."""
    return [p.strip() for v in header_values(head, b"sec-websocket-protocol")
            for p in v.split(b",") if p.strip()]


def as_sdk_handshake(head: bytes) -> tuple[bytes, bool]:
    """``head`` as the SDK's server takes it: a handshake offering the old subprotocol
    name and not the new one offers the new one instead (True: translated)."""
    protocols = offered_protocols(head)
    if SDK_PROTOCOL in protocols or OLD_PROTOCOL not in protocols:
        return head, False
    lines = [line for line in head.split(b"\r\n")
             if line.partition(b":")[0].strip().lower() != b"sec-websocket-protocol"]
    # the request line, the headers kept, the new offer, then the blank line(s)
    end = lines.index(b"") if b"" in lines else len(lines)
    lines.insert(end, b"Sec-WebSocket-Protocol: " + SDK_PROTOCOL)
    return b"\r\n".join(lines), True


def as_old_answer(answer: bytes) -> bytes:
    """The server's handshake answer naming the old subprotocol the client offered."""
    out = []
    for line in answer.split(b"\r\n"):
        name, sep, value = line.partition(b":")
        if sep and name.strip().lower() == b"sec-websocket-protocol" \
                and value.strip() == SDK_PROTOCOL:
            line = name + b": " + OLD_PROTOCOL
        out.append(line)
    return b"\r\n".join(out)


def loopback_identity() -> tuple[bytes, bytes, ssl.SSLContext]:
    """A certificate for 127.0.0.1 made for this process alone (a new key each time, PEM)
    with its key, and a client context that trusts it and nothing else: the SDK's server
    takes only TLS with it, so a web page that finds the SDK's loopback port cannot
    connect (a browser refuses a certificate nobody it trusts signed, and the port
    speaks no plain WebSocket), while the front end relays to it."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "auvrig-bridge-backend")])
    now = datetime.datetime.now(datetime.UTC)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=365))
            .add_extension(x509.SubjectAlternativeName(
                [x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), critical=False)
            .sign(key, hashes.SHA256()))
    cert_pem = cert.public_bytes(serialization.Encoding.PEM)
    key_pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                serialization.NoEncryption())
    return cert_pem, key_pem, ssl.create_default_context(cadata=cert_pem.decode())


def normal_origin(origin: str) -> str:
    """An Origin as compared: lower case, no trailing slash (browsers send neither)."""
    o = origin.strip().lower()
    return o if o == "file://" else o.rstrip("/")


def check_allowed_origin(origin: str) -> str:
    """An ``--allow-origin`` value, normalised; AuvrigError (one line) if it is not one."""
    o = normal_origin(origin)
    if o in ("null", "*", ""):
        raise AuvrigError(f"--allow-origin {origin!r}: refused; 'null' is what sandboxed "
                          "frames of any site send, and '*' would allow every web page")
    if o != "file://" and not _ORIGIN.fullmatch(o):
        raise AuvrigError(f"--allow-origin {origin!r}: not an origin; give "
                          "scheme://host[:port], e.g. https://foxglove.example.com")
    return o


def masked_text_frame(payload: bytes) -> bytes:
    """One client-to-server WebSocket text frame (FIN, masked, as RFC 6455 §5.3 asks)."""
    n = len(payload)
    if n < 126:
        head = bytes([0x81, 0x80 | n])
    elif n < 1 << 16:
        head = bytes([0x81, 0x80 | 126]) + n.to_bytes(2, "big")
    else:
        head = bytes([0x81, 0x80 | 127]) + n.to_bytes(8, "big")
    mask = os.urandom(4)
    return head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload))


def _response(status: str, text: str) -> bytes:
    body = (text[:300] + "\n").encode("utf-8", "replace")
    return (f"HTTP/1.1 {status}\r\nContent-Type: text/plain; charset=utf-8\r\n"
            f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n").encode() + body


class WsFront:
    """Listens on ``host:port``, relays allowed handshakes to ``127.0.0.1:backend_port``.

    ``opened()`` is called (on the front end's thread) for every allowed connection
    before it is relayed; it returns a key for the connection and bytes to send to
    the backend once it has switched protocols (whole WebSocket frames, or b"").
    ``closed(key)`` is called when that connection has ended. Both must be quick.
    """

    def __init__(self, host: str, port: int, backend_port: int,
                 allowed: Iterable[str] = (),
                 opened: Callable[[], tuple[object, bytes]] | None = None,
                 closed: Callable[[object], None] | None = None,
                 backend_tls: ssl.SSLContext | None = None):
        self.host, self.port, self.backend_port = host, port, backend_port
        #: how to reach the backend: over TLS trusting only its own certificate
        #: (:func:`loopback_identity`), so a browser cannot (None: plain)
        self.backend_tls = backend_tls
        self.allowed = {normal_origin(o) for o in (*DEFAULT_ORIGINS, *allowed)}
        self._opened = opened or (lambda: (None, b""))
        self._closed = closed or (lambda key: None)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: asyncio.AbstractServer | None = None
        self._thread: threading.Thread | None = None
        self._tasks: set[asyncio.Task] = set()
        self.stats = {"relayed": 0, "refused": 0}

    # --- lifecycle (caller's thread) ---------------------------------------------------
    def start(self) -> WsFront:
        """Bind and serve on a thread of its own; AuvrigError if the port cannot be had."""
        ready = threading.Event()
        failure: list[BaseException] = []

        def main() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            try:
                self._server = loop.run_until_complete(asyncio.start_server(
                    self._handle, self.host, self.port, limit=MAX_HEAD_BYTES))
                self.port = self._server.sockets[0].getsockname()[1]
            except OSError as exc:
                failure.append(exc)
                ready.set()
                loop.close()
                return
            ready.set()
            loop.run_forever()
            loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()

        self._thread = threading.Thread(target=main, name="ws-front", daemon=True)
        self._thread.start()
        ready.wait()
        if failure:
            raise AuvrigError(f"cannot listen on {self.host}:{self.port}: "
                              f"{failure[0].strerror or failure[0]}")
        return self

    def stop(self) -> None:
        """Close the listener and every relayed connection; wait for the thread."""
        loop = self._loop
        if loop is None or self._thread is None:
            return

        async def shutdown() -> None:
            if self._server is not None:
                self._server.close()
            for task in list(self._tasks):
                task.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)
            loop.stop()

        with contextlib.suppress(RuntimeError):  # the loop is already closed
            asyncio.run_coroutine_threadsafe(shutdown(), loop)
        self._thread.join(timeout=5)
        self._thread = None

    # --- one connection (the front end's thread) ---------------------------------------
    def origin_allowed(self, origins: list[str]) -> bool:
        """No Origin: allowed (not a browser); one allowed Origin: allowed; else not."""
        if not origins:
            return True
        return len(origins) == 1 and normal_origin(origins[0]) in self.allowed

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter):
        task = asyncio.current_task()
        self._tasks.add(task)
        try:
            if len(self._tasks) > MAX_CONNECTIONS:
                writer.write(_response("503 Service Unavailable",
                                       f"more than {MAX_CONNECTIONS} connections open"))
                return
            try:
                head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HEAD_TIMEOUT_S)
            except asyncio.LimitOverrunError:
                writer.write(_response("431 Request Header Fields Too Large",
                                       f"request head over {MAX_HEAD_BYTES} bytes"))
                return
            except TimeoutError:
                writer.write(_response("408 Request Timeout",
                                       f"no whole request within {HEAD_TIMEOUT_S:g} s"))
                return
            except asyncio.IncompleteReadError:
                return
            origins = [v.decode("latin-1").strip() for v in header_values(head, b"origin")]
            if not self.origin_allowed(origins):
                self.stats["refused"] += 1
                shown = ", ".join(o[:100] for o in origins[:3])
                writer.write(_response(
                    "403 Forbidden", f"origin not allowed: {shown} (the bridge allows "
                    "Foxglove's own app; start it with --allow-origin ORIGIN for more)"))
                return
            await self._relay(head, reader, writer)
        except (ConnectionError, OSError):
            pass  # the client or the backend went away: nothing to answer
        finally:
            with contextlib.suppress(Exception):
                await writer.drain()
            writer.close()
            self._tasks.discard(task)

    async def _relay(self, head: bytes, reader: asyncio.StreamReader,
                     writer: asyncio.StreamWriter) -> None:
        key, extra = self._opened()
        try:
            b_reader, b_writer = await asyncio.open_connection(
                "127.0.0.1", self.backend_port, ssl=self.backend_tls,
                server_hostname="127.0.0.1" if self.backend_tls else None)
        except OSError:
            self._closed(key)
            writer.write(_response("502 Bad Gateway", "the bridge's server is not there"))
            return
        self.stats["relayed"] += 1
        try:
            # The backend's answer to the handshake first: the frames in ``extra`` may
            # follow only once it has switched protocols (it refuses bytes before).
            sent, translated = as_sdk_handshake(head)
            b_writer.write(sent)
            try:
                answer = await asyncio.wait_for(b_reader.readuntil(b"\r\n\r\n"),
                                                HEAD_TIMEOUT_S)
            except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, TimeoutError):
                writer.write(_response("502 Bad Gateway", "the bridge's server did not answer"))
                return
            writer.write(as_old_answer(answer) if translated else answer)
            if answer.startswith(b"HTTP/1.1 101") and extra:
                b_writer.write(extra)
            pumps = [asyncio.ensure_future(self._pump(reader, b_writer)),
                     asyncio.ensure_future(self._pump(b_reader, writer))]
            # Either side closing ends the connection: a WebSocket is over once
            # one side has gone (its closing handshake has been relayed by then).
            _, pending = await asyncio.wait(pumps, return_when=asyncio.FIRST_COMPLETED)
            for p in pending:
                p.cancel()
            await asyncio.gather(*pumps, return_exceptions=True)
        finally:
            b_writer.close()
            self._closed(key)

    @staticmethod
    async def _pump(src: asyncio.StreamReader, dst: asyncio.StreamWriter) -> None:
        with contextlib.suppress(ConnectionError, OSError):
            while True:
                data = await src.read(CHUNK_BYTES)
                if not data:
                    return
                dst.write(data)
                await dst.drain()  # back-pressure: a slow reader slows its sender only
