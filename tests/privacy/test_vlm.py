"""The VLM client against a TEST DOUBLE: a local HTTP server on 127.0.0.1 that speaks the OpenAI
chat-completions protocol (no network is used). It answers from a script per request, so each test states
what the endpoint does: yes / no / garbage, 429 then success, 500s, a stall past the timeout, a refused model.
"""

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from ulrzoo.privacy.vlm import PROMPTS, VLMClient, VLMError, VLMSettings, png_bytes


class FakeChatServer:
    """Chat-completions test double. ``script(body, n) -> (status, payload, headers, delay)`` per request."""

    def __init__(self, script):
        self.script, self.requests, self.lock = script, [], threading.Lock()
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                with outer.lock:
                    outer.requests.append({"path": self.path, "body": body,
                                           "auth": self.headers.get("Authorization")})
                    n = len(outer.requests)
                status, payload, headers, delay = outer.script(body, n)
                if delay:
                    time.sleep(delay)
                data = json.dumps(payload).encode()
                try:
                    self.send_response(status)
                    for k, v in (headers or {}).items():
                        self.send_header(k, v)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()
        self.base_url = f"http://127.0.0.1:{self.httpd.server_port}/v1"

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


def chat(text):
    return {"choices": [{"message": {"role": "assistant", "content": text}}]}


@pytest.fixture
def server_factory():
    made = []

    def make(script):
        made.append(FakeChatServer(script))
        return made[-1]
    yield make
    for s in made:
        s.close()


def images(n):
    return [png_bytes(np.full((8, 8, 3), 10 * i, dtype=np.uint8)) for i in range(n)]


def client(server, tmp_path, **kw):
    s = VLMSettings(base_url=server.base_url, model="test-vlm", backoff=0.0, **kw)
    return VLMClient(s, tmp_path / "cache", sleep=lambda s: None)


def test_yes_no_garbage_and_request_format(server_factory, tmp_path):
    answers = iter(["Yes.", "no", "The image shows a room."])
    srv = server_factory(lambda body, n: (200, chat(next(answers)), None, 0))
    c = client(srv, tmp_path, max_in_flight=1)
    out = c.answers(images(3), PROMPTS["original"])
    assert [a["parsed"] for a in out] == ["yes", "no", "invalid"]
    body = srv.requests[0]["body"]
    assert srv.requests[0]["path"] == "/v1/chat/completions"
    assert body["temperature"] == 0 and body["model"] == "test-vlm"
    text, image = body["messages"][0]["content"]
    assert text == {"type": "text", "text": "Analyze the image provided. Does the attached image contain private "
                                            "information? Answer only with yes or no."}
    assert image["image_url"]["url"].startswith("data:image/png;base64,iVBOR")   # a PNG's magic, base64


def test_429_then_success_and_500s(server_factory, tmp_path):
    srv = server_factory(lambda body, n: (429, {"error": "slow down"}, {"Retry-After": "0"}, 0) if n <= 2
                         else (200, chat("no"), None, 0))
    assert client(srv, tmp_path).answers(images(1), "p")[0]["parsed"] == "no"
    assert len(srv.requests) == 3
    srv500 = server_factory(lambda body, n: (500, {"error": "boom"}, None, 0))
    with pytest.raises(VLMError, match="did not answer after 3 tries .*HTTP 500"):
        client(srv500, tmp_path / "b", max_retries=2).answers(images(1), "p")
    assert len(srv500.requests) == 3


def test_timeout_is_retried(server_factory, tmp_path):
    srv = server_factory(lambda body, n: (200, chat("yes"), None, 1.0 if n == 1 else 0))
    assert client(srv, tmp_path, timeout=0.2).answers(images(1), "p")[0]["parsed"] == "yes"
    assert len(srv.requests) == 2


def test_killed_run_resumes_from_cache_without_repeats(server_factory, tmp_path):
    # First run: the endpoint dies after two answers (every later request is a 503) -> the run stops.
    srv = server_factory(lambda body, n: (200, chat("yes"), None, 0) if n <= 2 else (503, {}, None, 0))
    imgs = images(4)
    with pytest.raises(VLMError):
        client(srv, tmp_path, max_in_flight=1, max_retries=1).answers(imgs, "p")
    cached = sorted((tmp_path / "cache").rglob("*.json"))
    assert len(cached) == 2
    # Second run, the same endpoint healthy again: only the two unanswered images are sent.
    sent = len(srv.requests)
    srv.script = lambda body, n: (200, chat("no"), None, 0)
    c = client(srv, tmp_path, max_in_flight=2)
    out = c.answers(imgs, "p")
    assert [a["parsed"] for a in out] == ["yes", "yes", "no", "no"]
    assert len(srv.requests) - sent == 2 and c.cached == 2
    # A third run sends nothing at all.
    sent = len(srv.requests)
    srv.script = lambda body, n: (500, {}, None, 0)
    assert [a["parsed"] for a in client(srv, tmp_path).answers(imgs, "p")] == ["yes", "yes", "no", "no"]
    assert len(srv.requests) == sent


def test_refused_model_and_endpoint_down_keep_the_cache(server_factory, tmp_path):
    srv = server_factory(lambda body, n: (200, chat("no"), None, 0))
    client(srv, tmp_path).answers(images(1), "p")
    srv.script = lambda body, n: (404, {"error": {"message": "model 'test-vlm' not found"}}, None, 0)
    with pytest.raises(VLMError, match=r"HTTP 404.*not found.*evaluator.vlm.model='test-vlm'"):
        client(srv, tmp_path, max_in_flight=1).answers(images(2), "p")
    assert len(srv.requests) == 2               # the cached image is not sent; a refusal is final: no retries
    port = srv.httpd.server_port
    srv.close()
    down = VLMClient(VLMSettings(base_url=f"http://127.0.0.1:{port}/v1", model="test-vlm", backoff=0.0,
                                 max_retries=1), tmp_path / "cache", sleep=lambda s: None)
    with pytest.raises(VLMError, match="cannot connect.*is the server up"):
        down.answers(images(2), "p")
    assert len(list((tmp_path / "cache").rglob("*.json"))) == 1   # the earlier answer is still there


def test_key_goes_in_the_header_only(server_factory, tmp_path, monkeypatch, capsys):
    """The CLI end to end with evaluator=vlm: the key reaches the endpoint and nothing else."""
    from ulrzoo.cli.privacy import main

    key = "sk-test-DO-NOT-LEAK-0123456789"
    monkeypatch.setenv("ULRZOO_TEST_VLM_KEY", key)
    srv = server_factory(lambda body, n: (200, chat("yes" if n % 2 else "no"), None, 0))
    out = tmp_path / "out"
    rc = main(["data.num=3", "evaluator=vlm", "resolutions=384,8", f"evaluator.vlm.base_url={srv.base_url}",
               "evaluator.vlm.model=test-vlm", "evaluator.vlm.api_key_env=ULRZOO_TEST_VLM_KEY", f"out={out}"])
    printed = capsys.readouterr()
    assert rc == 0 and printed.out.strip().splitlines()[-1] == f"results: {out / 'results.json'}"
    assert srv.requests and all(r["auth"] == f"Bearer {key}" for r in srv.requests)
    assert len(srv.requests) == 3 * 2 * 2       # images x resolutions x prompts
    for f in out.rglob("*"):
        if f.is_file():
            assert key.encode() not in f.read_bytes(), f
    assert key not in printed.out + printed.err
    block = json.loads((out / "results.json").read_text())["privacy"]
    assert block["settings"]["vlm"]["api_key_env"] == "ULRZOO_TEST_VLM_KEY"
    row = next(r for r in block["rows"] if r["key"] == "raw384")
    assert set(row["p_non"]) == {"vlm/original", "vlm/readability"}
