"""NTRIP caster protocol, versions 1.0 and 2.0 (RTCM 10410.1 "Networked Transport of RTCM via
Internet Protocol", v2.0 with amendment 1; v1.0 as BKG's reference caster and RTKLIB speak it):
request parsing, the sourcetable, and the response heads.  Pure logic; the sockets are in
``server.py``.

- A request is ``GET /<mountpoint> HTTP/1.x``; ``Ntrip-Version: Ntrip/2.0`` makes it v2.
- ``GET /`` (or any path that is not a mountpoint, in v1) -> the sourcetable
  (``SOURCETABLE 200 OK`` in v1; ``HTTP/1.1 200 OK`` with ``Content-Type: gnss/sourcetable`` in
  v2).  In v2 an unknown mountpoint is ``404 Not Found``.
- ``GET /<mountpoint>`` -> the data stream: ``ICY 200 OK\\r\\n\\r\\n`` then raw RTCM 3 (v1),
  ``HTTP/1.1 200 OK`` with ``Content-Type: gnss/data`` and ``Transfer-Encoding: chunked``, one
  chunk per RTCM frame (v2).
- With a user configured, the mountpoint needs ``Authorization: Basic`` with it, else ``401``.
- Anything else: ``400 Bad Request`` / ``405 Method Not Allowed``, then close.
"""

from __future__ import annotations

import base64
import binascii
import datetime as _dt
import hmac
from dataclasses import dataclass, field

SERVER = "archytas-ntrip/1.0"
MAX_HEAD = 8192


class NtripError(ValueError):
    """A request refused with an HTTP status."""

    def __init__(self, status: str, message: str):
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class NtripRequest:
    method: str
    path: str
    http_version: str
    ntrip_version: int  # 1 or 2
    headers: dict[str, str] = field(default_factory=dict)

    @property
    def mountpoint(self) -> str:
        return self.path.lstrip("/").split("?", 1)[0]

    def basic_auth(self) -> tuple[str, str] | None:
        value = self.headers.get("authorization", "")
        scheme, _, token = value.partition(" ")
        if scheme.lower() != "basic" or not token:
            return None
        try:
            user, sep, pw = base64.b64decode(token.strip(), validate=True).decode().partition(":")
        except (binascii.Error, UnicodeDecodeError):
            return None
        return (user, pw) if sep else None


@dataclass(frozen=True)
class Mountpoint:
    name: str
    identifier: str
    format_details: str  # e.g. "1004(1),1005(10),1019"
    lat_deg: float
    lon_deg: float
    bitrate_bps: int = 2400
    country: str = "XXX"  # ISO 3166 alpha-3; the bench's sites are not tied to one

    def str_line(self, authenticated: bool) -> str:
        """Sourcetable STR record (NTRIP 2.0 Table 7): mountpoint; identifier; format;
        format-details; carrier (1 = L1); nav-system; network; country; latitude; longitude;
        nmea (0: no GGA needed); solution (0: single base); generator; compression;
        authentication (N none, B basic); fee; bitrate; misc."""
        return ";".join(["STR", self.name, self.identifier, "RTCM 3.2", self.format_details, "1",
                         "GPS", "ARCHYTAS", self.country, f"{self.lat_deg:.2f}",
                         f"{self.lon_deg:.2f}", "0", "0", "archytas", "none",
                         "B" if authenticated else "N", "N", str(self.bitrate_bps), ""])


def parse_request(head: bytes) -> NtripRequest:
    """The request line and headers (everything up to the blank line)."""
    if len(head) > MAX_HEAD:
        raise NtripError("400 Bad Request", "request head too long")
    try:
        text = head.decode("latin-1")
    except UnicodeDecodeError:  # latin-1 decodes every byte; kept for clarity of intent
        raise NtripError("400 Bad Request", "undecodable request") from None
    lines = text.split("\r\n")
    parts = lines[0].split(" ")
    if len(parts) != 3 or not parts[2].startswith("HTTP/1.") or not parts[1].startswith("/"):
        raise NtripError("400 Bad Request", f"bad request line {lines[0][:80]!r}")
    method, path, version = parts
    headers: dict[str, str] = {}
    for line in lines[1:]:
        if not line:
            continue
        k, sep, v = line.partition(":")
        if not sep:
            raise NtripError("400 Bad Request", f"bad header line {line[:80]!r}")
        headers[k.strip().lower()] = v.strip()
    ntrip2 = headers.get("ntrip-version", "").lower() == "ntrip/2.0"
    if method != "GET":
        raise NtripError("405 Method Not Allowed", f"method {method} (only GET)")
    return NtripRequest(method, path, version, 2 if ntrip2 else 1, headers)


def sourcetable(mounts: list[Mountpoint], authenticated: bool) -> bytes:
    body = "".join(m.str_line(authenticated) + "\r\n" for m in mounts) + "ENDSOURCETABLE\r\n"
    return body.encode("ascii")


def _date() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%a, %d %b %Y %H:%M:%S GMT")


def head_sourcetable(version: int, body: bytes) -> bytes:
    if version == 2:
        lines = ["HTTP/1.1 200 OK", "Ntrip-Version: Ntrip/2.0", f"Server: {SERVER}",
                 f"Date: {_date()}", "Content-Type: gnss/sourcetable",
                 f"Content-Length: {len(body)}", "Connection: close"]
    else:
        lines = ["SOURCETABLE 200 OK", f"Server: {SERVER}", "Content-Type: text/plain",
                 f"Content-Length: {len(body)}"]
    return ("\r\n".join(lines) + "\r\n\r\n").encode("ascii")


def head_stream(version: int) -> bytes:
    if version == 2:
        lines = ["HTTP/1.1 200 OK", "Ntrip-Version: Ntrip/2.0", f"Server: {SERVER}",
                 f"Date: {_date()}", "Content-Type: gnss/data", "Transfer-Encoding: chunked",
                 "Cache-Control: no-store, no-cache, max-age=0", "Pragma: no-cache",
                 "Connection: close"]
        return ("\r\n".join(lines) + "\r\n\r\n").encode("ascii")
    return b"ICY 200 OK\r\n\r\n"


def head_error(version: int, status: str, message: str, realm: str | None = None) -> bytes:
    body = (message + "\r\n").encode("latin-1", "replace")
    proto = "HTTP/1.1" if version == 2 else "HTTP/1.0"
    lines = [f"{proto} {status}", f"Server: {SERVER}", "Content-Type: text/plain",
             f"Content-Length: {len(body)}", "Connection: close"]
    if version == 2:
        lines.insert(1, "Ntrip-Version: Ntrip/2.0")
    if realm is not None:
        lines.append(f'WWW-Authenticate: Basic realm="{realm}"')
    return ("\r\n".join(lines) + "\r\n\r\n").encode("ascii") + body


def chunk(data: bytes) -> bytes:
    """One HTTP/1.1 chunk (NTRIP v2 data)."""
    return f"{len(data):X}\r\n".encode("ascii") + data + b"\r\n"


@dataclass(frozen=True)
class Decision:
    head: bytes
    body: bytes = b""
    stream: bool = False  # stay open and send data
    version: int = 1


def decide(req: NtripRequest, mounts: list[Mountpoint], user: str = "",
           password: str = "") -> Decision:
    """What the caster answers to one request."""
    names = {m.name: m for m in mounts}
    authenticated = bool(user)
    v = req.ntrip_version
    mp = req.mountpoint
    if mp == "" or (mp not in names and v == 1):
        body = sourcetable(mounts, authenticated)
        return Decision(head_sourcetable(v, body), body, False, v)
    if mp not in names:
        return Decision(head_error(v, "404 Not Found", f"no mountpoint {mp!r}"), version=v)
    if authenticated:
        got = req.basic_auth()
        if got is None or not (hmac.compare_digest(got[0], user)
                               and hmac.compare_digest(got[1], password)):
            return Decision(head_error(v, "401 Unauthorized", "authorization required",
                                       realm=f"/{mp}"), version=v)
    return Decision(head_stream(v), b"", True, v)
