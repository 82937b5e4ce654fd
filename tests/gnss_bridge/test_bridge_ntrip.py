"""NTRIP caster protocol logic (emulators/gnss_bridge/ntrip.py).  Reference: RTCM 10410.1 NTRIP
2.0 (request and response heads, sourcetable STR record of 19 fields ending ENDSOURCETABLE,
chunked data, 401/404) and NTRIP 1.0 as RTKLIB's client reads it ("ICY 200 OK")."""

from __future__ import annotations

import base64

import pytest

from emulators.gnss_bridge import ntrip

MOUNTS = [ntrip.Mountpoint("ARCHYTAS", "station", "1004(1),1005(10),1019", 36.58, -121.83)]


def req(text: str) -> ntrip.NtripRequest:
    return ntrip.parse_request(text.replace("\n", "\r\n").encode() + b"\r\n")


def test_v1_stream_and_sourcetable():
    d = ntrip.decide(req("GET /ARCHYTAS HTTP/1.0\nUser-Agent: NTRIP RTKLIB/2.4.3\n"), MOUNTS)
    assert d.stream and d.head == b"ICY 200 OK\r\n\r\n" and d.version == 1
    for path in ("/", "/NOPE"):  # v1: an unknown mountpoint gets the sourcetable
        d = ntrip.decide(req(f"GET {path} HTTP/1.0\n"), MOUNTS)
        assert not d.stream and d.head.startswith(b"SOURCETABLE 200 OK\r\n")
        assert f"Content-Length: {len(d.body)}".encode() in d.head
    lines = d.body.decode().split("\r\n")
    assert lines[-2:] == ["ENDSOURCETABLE", ""]
    fields = lines[0].split(";")
    assert fields[:2] == ["STR", "ARCHYTAS"] and len(fields) == 19
    assert fields[9:11] == ["36.58", "-121.83"] and fields[15] == "N"


def test_v2_stream_sourcetable_and_404():
    h = "Ntrip-Version: Ntrip/2.0\n"
    d = ntrip.decide(req(f"GET /ARCHYTAS HTTP/1.1\n{h}"), MOUNTS)
    assert d.stream and d.version == 2
    head = d.head.decode()
    assert head.startswith("HTTP/1.1 200 OK\r\n") and "Transfer-Encoding: chunked" in head
    assert "Content-Type: gnss/data" in head and head.endswith("\r\n\r\n")
    d = ntrip.decide(req(f"GET / HTTP/1.1\n{h}"), MOUNTS)
    assert b"Content-Type: gnss/sourcetable" in d.head and d.body.endswith(b"ENDSOURCETABLE\r\n")
    d = ntrip.decide(req(f"GET /NOPE HTTP/1.1\n{h}"), MOUNTS)
    assert d.head.startswith(b"HTTP/1.1 404 Not Found") and not d.stream


def test_chunk():
    assert ntrip.chunk(b"\xd3" * 26) == b"1A\r\n" + b"\xd3" * 26 + b"\r\n"


@pytest.mark.parametrize("version_header", ["", "Ntrip-Version: Ntrip/2.0\n"])
def test_basic_auth(version_header):
    tok = base64.b64encode(b"rover:s3cret").decode()
    bad = base64.b64encode(b"rover:wrong").decode()
    ok = ntrip.decide(req(f"GET /ARCHYTAS HTTP/1.1\n{version_header}Authorization: Basic {tok}\n"),
                      MOUNTS, "rover", "s3cret")
    assert ok.stream
    for auth in (f"Authorization: Basic {bad}\n", "", "Authorization: Basic !!!\n"):
        d = ntrip.decide(req(f"GET /ARCHYTAS HTTP/1.1\n{version_header}{auth}"), MOUNTS,
                         "rover", "s3cret")
        assert not d.stream and b"401 Unauthorized" in d.head.split(b"\r\n")[0]
        assert b'WWW-Authenticate: Basic realm="/ARCHYTAS"' in d.head
    st = ntrip.decide(req("GET / HTTP/1.0\n"), MOUNTS, "rover", "s3cret")
    assert st.body.split(b";")[15] == b"B"  # the sourcetable says authentication: basic


@pytest.mark.parametrize("head, status", [
    ("POST /ARCHYTAS HTTP/1.1\n", "405"),
    ("GET /ARCHYTAS\n", "400"),
    ("GET ARCHYTAS HTTP/1.0\n", "400"),
    ("GET /ARCHYTAS HTTP/1.0\nno colon here\n", "400"),
    ("\x00\xff garbage", "400"),
])
def test_bad_requests(head, status):
    with pytest.raises(ntrip.NtripError) as exc:
        req(head)
    assert exc.value.status.startswith(status)


def test_head_too_long():
    with pytest.raises(ntrip.NtripError):
        ntrip.parse_request(b"GET / HTTP/1.0\r\n" + b"X: y\r\n" * 2000 + b"\r\n")
