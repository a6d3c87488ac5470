"""The VLM client against a misbehaving endpoint (issue 26). The server here is a TEST DOUBLE: a loopback HTTP
server on 127.0.0.1 (http.server in a thread, no network) whose handler writes raw bytes, so a test can drip a
response a byte at a time, echo the request's headers in its error body, send a huge body, or answer nonsense.
"""

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from ulrzoo.privacy.vlm import PROMPTS, VLMClient, VLMError, VLMSettings, png_bytes

KEY = "sk-test-DO-NOT-LEAK-0123456789abcdef"


class LoopbackServer:
    """Test double: ``handle(handler, request_headers, n)`` writes the whole response itself (status line,
    headers, body) on ``handler.wfile``; ``requests`` records each request's headers."""

    def __init__(self, handle):
        self.handle, self.requests, self.lock = handle, [], threading.Lock()
        outer = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *a):
                pass

            def do_POST(self):
                self.rfile.read(int(self.headers["Content-Length"]))
                with outer.lock:
                    outer.requests.append(dict(self.headers))
                    n = len(outer.requests)
                try:
                    outer.handle(self, dict(self.headers), n)
                    self.wfile.flush()
                except (BrokenPipeError, ConnectionResetError, OSError):
                    pass
                self.close_connection = True

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()
        self.base_url = f"http://127.0.0.1:{self.httpd.server_port}/v1"

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


def chat(text):
    return json.dumps({"choices": [{"message": {"role": "assistant", "content": text}}]}).encode()


def send(h, status, body: bytes, headers=None, length=True):
    h.wfile.write(f"HTTP/1.1 {status} X\r\n".encode())
    for k, v in {"Content-Type": "application/json", **(headers or {})}.items():
        h.wfile.write(f"{k}: {v}\r\n".encode())
    if length:
        h.wfile.write(f"Content-Length: {len(body)}\r\n".encode())
    h.wfile.write(b"Connection: close\r\n\r\n" + body)


@pytest.fixture
def serve():
    made = []

    def make(handle):
        made.append(LoopbackServer(handle))
        return made[-1]
    yield make
    for s in made:
        s.close()


def client(srv, tmp_path, **kw):
    kw = {"max_retries": 0, "backoff": 0.0, **kw}
    return VLMClient(VLMSettings(base_url=srv.base_url, model="test-vlm", **kw), tmp_path / "cache",
                     sleep=lambda s: None)


def image():
    return png_bytes(np.full((8, 8, 3), 7, dtype=np.uint8))


def cached(tmp_path):
    return sorted((tmp_path / "cache").rglob("*.json"))


# ---- Bad 1: the timeout bounds the whole request; a huge answer is refused -------------------------------

def drip_body(h, headers, n):
    """Headers at once, then the (valid) body a byte every 0.05 s: ~3 s in all."""
    body = chat("yes") + b" " * 40
    h.wfile.write(b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n"
                  + f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode())
    for b in body:
        h.wfile.write(bytes([b]))
        h.wfile.flush()
        time.sleep(0.05)


def drip_headers(h, headers, n):
    """The status line and headers a byte every 0.05 s (~3 s), then a valid body."""
    body = chat("yes")
    head = (b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nX-Pad: " + b"a" * 20
            + f"\r\nContent-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode())
    for b in head:
        h.wfile.write(bytes([b]))
        h.wfile.flush()
        time.sleep(0.05)
    h.wfile.write(body)


@pytest.mark.parametrize("handle", [drip_body, drip_headers], ids=["body", "headers"])
def test_a_dripping_server_is_cut_at_the_timeout(serve, tmp_path, handle):
    srv = serve(handle)
    c = client(srv, tmp_path, timeout=0.5)
    started = time.monotonic()
    with pytest.raises(VLMError, match=r"did not answer after 1 tries .*no complete answer within "
                                       r"evaluator.vlm.timeout=0.5 s"):
        c.answers([image()], PROMPTS["original"])
    assert time.monotonic() - started < 1.5       # a wall-clock deadline, not a per-read socket timeout
    assert cached(tmp_path) == []


def test_the_timeout_deadline_holds_for_each_retry(serve, tmp_path):
    srv = serve(drip_body)
    started = time.monotonic()
    with pytest.raises(VLMError, match="after 3 tries"):
        client(srv, tmp_path, timeout=0.3, max_retries=2).answers([image()], "p")
    assert time.monotonic() - started < 2.0 and len(srv.requests) == 3


def test_a_huge_answer_is_refused_and_not_cached(serve, tmp_path):
    big = chat("yes") + b" " * 5_000_000                                # valid JSON, 5 MB
    srv = serve(lambda h, headers, n: send(h, 200, big))
    with pytest.raises(VLMError, match=r"over 5000\d+ bytes.*max_response_bytes=4000000.*not cached"):
        client(srv, tmp_path).answers([image()], "p")
    assert cached(tmp_path) == []
    # without a Content-Length (read to the end): the limit counts what arrives
    srv2 = serve(lambda h, headers, n: send(h, 200, chat("no") + b" " * 50_000, length=False))
    with pytest.raises(VLMError, match="max_response_bytes=10000"):
        client(srv2, tmp_path, max_response_bytes=10_000).answers([image()], "p")
    assert cached(tmp_path) == []
    # under the limit it is an answer
    assert client(srv2, tmp_path).answers([image()], "p")[0]["parsed"] == "no"


# ---- Bad 2: the key is redacted from whatever a server answers -------------------------------------------

def echo_headers(status):
    def handle(h, headers, n):
        send(h, status, json.dumps({"error": f"invalid api key: {headers.get('Authorization')}",
                                    "x-api-key": KEY, "headers": headers}).encode())
    return handle


@pytest.mark.parametrize("status", [400, 401, 403, 404, 422, 418])
def test_the_key_is_redacted_from_error_bodies(serve, tmp_path, monkeypatch, status):
    monkeypatch.setenv("ULRZOO_TEST_VLM_KEY", KEY)
    srv = serve(echo_headers(status))
    with pytest.raises(VLMError) as err:
        client(srv, tmp_path, api_key_env="ULRZOO_TEST_VLM_KEY").answers([image()], "p")
    text = str(err.value)
    assert srv.requests[0]["Authorization"] == f"Bearer {KEY}"          # it was sent ...
    assert f"HTTP {status}" in text and "Bearer [redacted]" in text     # ... and is not shown
    assert KEY not in text and KEY[:20] not in text


def test_the_key_is_redacted_from_answers_and_malformed_200s(serve, tmp_path, monkeypatch):
    monkeypatch.setenv("ULRZOO_TEST_VLM_KEY", KEY)
    srv = serve(lambda h, headers, n: send(h, 200, chat(f"yes. {headers['Authorization']} / {KEY}")))
    c = client(srv, tmp_path, api_key_env="ULRZOO_TEST_VLM_KEY")
    entry = c.answers([image()], "p")[0]
    assert entry["parsed"] == "yes" and KEY not in entry["answer"] and "[redacted]" in entry["answer"]
    assert all(KEY.encode() not in f.read_bytes() for f in cached(tmp_path))
    bad = serve(lambda h, headers, n: send(h, 200, f"not json {headers['Authorization']}".encode()))
    with pytest.raises(VLMError, match="without choices") as err:
        client(bad, tmp_path / "b", api_key_env="ULRZOO_TEST_VLM_KEY").answers([image()], "p")
    assert KEY not in str(err.value)


def test_cli_never_prints_the_key(serve, tmp_path, monkeypatch, capsys):
    from ulrzoo.cli.privacy import main

    monkeypatch.setenv("ULRZOO_TEST_VLM_KEY", KEY)
    srv = serve(echo_headers(401))
    rc = main(["data.num=1", "evaluator=vlm", "resolutions=8", f"evaluator.vlm.base_url={srv.base_url}",
               "evaluator.vlm.api_key_env=ULRZOO_TEST_VLM_KEY", "evaluator.vlm.max_retries=0",
               f"out={tmp_path / 'out'}"])
    printed = capsys.readouterr()
    assert rc == 1 and "HTTP 401" in printed.err and printed.err.count("\n") == 1
    assert KEY not in printed.out + printed.err and "Bearer [redacted]" in printed.err
    assert not (tmp_path / "out" / "results.json").exists()


# ---- Weak: invalid answers, the cache key ------------------------------------------------------------------

def test_invalid_answers_are_not_cached_and_the_cache_is_per_endpoint(serve, tmp_path):
    answers = {"n": 0}

    def nonsense(h, headers, n):
        answers["n"] += 1
        send(h, 200, json.dumps({"choices": [{"message": {"content": None if n == 1 else "Maybe"}}]}).encode())
    srv = serve(nonsense)
    c = client(srv, tmp_path)
    assert [a["parsed"] for a in c.answers([image()], "p")] == ["invalid"]          # null content
    assert [a["parsed"] for a in c.answers([image()], "p")] == ["invalid"]          # asked again: "Maybe"
    assert len(srv.requests) == 2 and cached(tmp_path) == []
    yes = serve(lambda h, headers, n: send(h, 200, chat("Yes")))
    assert client(yes, tmp_path).answers([image()], "p")[0]["parsed"] == "yes"
    assert len(cached(tmp_path)) == 1
    # the same model name at another endpoint is another judge: not answered from the first one's cache
    no = serve(lambda h, headers, n: send(h, 200, chat("No")))
    assert client(no, tmp_path).answers([image()], "p")[0]["parsed"] == "no" and len(no.requests) == 1
    # an invalid entry left in the cache (an older version) is asked again, not trusted
    assert len(cached(tmp_path)) == 2
    f = next(f for f in cached(tmp_path) if json.loads(f.read_text())["base_url"] == yes.base_url)
    f.write_text(json.dumps({**json.loads(f.read_text()), "answer": "Maybe", "parsed": "invalid"}))
    again = client(yes, tmp_path)
    assert again.answers([image()], "p")[0]["parsed"] == "yes" and again.cached == 0


@pytest.mark.parametrize("content", [None, "Maybe"])
def test_cli_all_answers_invalid_is_an_error(serve, tmp_path, capsys, content):
    from ulrzoo.cli.privacy import main

    srv = serve(lambda h, headers, n: send(h, 200, json.dumps({"choices": [{"message": {"content": content}}]})
                                           .encode()))
    out = tmp_path / "out"
    rc = main(["data.num=1", "evaluator=vlm", "resolutions=8", f"evaluator.vlm.base_url={srv.base_url}",
               f"out={out}"])
    err = capsys.readouterr().err
    assert rc == 1
    line = next(x for x in err.splitlines() if x.startswith("error:"))
    assert "all 2 answers were invalid" in line and "nothing written" in line
    assert not (out / "results.json").exists() and not list((out / "vlm_cache").rglob("*.json"))


def test_cli_some_answers_invalid_are_counted(serve, tmp_path, capsys, caplog):
    from ulrzoo.cli.privacy import main

    srv = serve(lambda h, headers, n: send(h, 200, chat("Maybe" if n == 1 else "no")))
    out = tmp_path / "out"
    with caplog.at_level("WARNING", logger="ulrzoo"):
        rc = main(["data.num=1", "evaluator=vlm", "resolutions=8", f"evaluator.vlm.base_url={srv.base_url}",
                   "evaluator.vlm.max_in_flight=1", f"out={out}"])
    assert rc == 0
    assert any("vlm: 1 of 2 answers were invalid" in r.getMessage() and "'Maybe'" in r.getMessage()
               for r in caplog.records)
    row = json.loads((out / "results.json").read_text())["privacy"]["rows"][0]
    assert row["p_non"]["vlm/original"]["invalid"] + row["p_non"]["vlm/readability"]["invalid"] == 1


@pytest.mark.parametrize("arg, key", [("evaluator.vlm.timeout=abc", "evaluator.vlm.timeout=abc"),
                                      ("evaluator.vlm.timeout=0", "evaluator.vlm.timeout=0"),
                                      ("evaluator.vlm.max_retries=1.5", "evaluator.vlm.max_retries=1.5"),
                                      ("evaluator.vlm.max_response_bytes=-1", "evaluator.vlm.max_response_bytes"),
                                      ("evaluator.vlm.base_url=localhost:8000", "evaluator.vlm.base_url")])
def test_cli_bad_vlm_settings_are_one_line(tmp_path, capsys, arg, key):
    from ulrzoo.cli.privacy import main

    assert main(["data.num=1", "evaluator=vlm", arg, f"out={tmp_path / 'o'}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {key}") and err.count("\n") == 1
    assert not (tmp_path / "o").exists()          # refused before OUT is made
