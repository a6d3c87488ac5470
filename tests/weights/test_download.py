"""``ulrzoo weights download``: files served from 127.0.0.1 by the test itself (right hash, wrong hash, a server
that drops the connection midway); no partial file may remain. The Hugging Face path is checked with a stand-in
for ``hf_hub_download`` that writes the hub's cache layout. Nothing here reaches the network."""

from __future__ import annotations

import ast
import hashlib
import os
import socket
import struct
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from ulrzoo.weights import lookup
from ulrzoo.weights.download import DownloadError, download
from ulrzoo.weights.registry import WeightSpec

DATA = os.urandom(200_000)
SHA = hashlib.sha256(DATA).hexdigest()
WRONG = "0" * 64


class Handler(BaseHTTPRequestHandler):
    def log_message(self, *args):   # quiet
        pass

    def _head(self):
        self.send_response(200)
        self.send_header("Content-Length", str(len(DATA)))
        self.end_headers()

    def do_HEAD(self):
        self._head()

    def do_GET(self):
        self._head()
        if self.path.startswith("/good") or self.path.startswith("/bad"):
            self.wfile.write(DATA)
            return
        self.wfile.write(DATA[: len(DATA) // 2])   # then the server goes away mid-transfer
        self.wfile.flush()
        if self.path.startswith("/reset"):   # a reset (RST), not an orderly close
            self.connection.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        self.connection.close()
        self.close_connection = True


@pytest.fixture(scope="module")
def server():
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


@pytest.fixture
def env(tmp_path, monkeypatch):
    for name in ("TORCH_HOME", "HF_HOME", "HF_HUB_CACHE", "HUGGINGFACE_HUB_CACHE", "XDG_CACHE_HOME", "ULRZOO_WEIGHTS"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    (tmp_path / "weights").mkdir()
    return tmp_path


def url_spec(key: str, url: str, name: str, sha256: str | None = None, hash_in_name: bool = False) -> WeightSpec:
    return WeightSpec(key, (name,), f"test file {key}", "tests", url, sha256=sha256, hash_in_name=hash_in_name)


def files_in(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_right_hash_lands_where_the_lookup_reads_it(env, server):
    weights = env / "weights"
    spec = url_spec("good", f"{server}/good.pth", f"good-{SHA[:8]}.pth", hash_in_name=True)
    fetched = download(spec, weights, progress=False)
    assert fetched.path == weights / f"good-{SHA[:8]}.pth" and fetched.path.read_bytes() == DATA
    assert fetched.sha256 == SHA and SHA[:8] in fetched.checked
    assert files_in(weights) == [f"good-{SHA[:8]}.pth"]   # no temp file left beside it
    assert lookup.locate(spec, weights, search_caches=False).path == fetched.path


def test_wrong_hash_deletes_the_file_and_names_both_hashes(env, server):
    weights = env / "weights"
    spec = url_spec("bad", f"{server}/bad.pth", "bad.pth", sha256=WRONG)
    with pytest.raises(DownloadError) as err:
        download(spec, weights, progress=False)
    message = str(err.value)
    assert f"expected {WRONG}" in message and f"got {SHA}" in message and "deleted" in message
    assert files_in(weights) == []


def test_dropped_connection_leaves_no_partial_file(env, server):
    weights = env / "weights"
    spec = url_spec("drop", f"{server}/drop.pth", "drop.pth")   # no hash: the announced size catches it
    with pytest.raises(DownloadError, match=rf"stopped at {len(DATA) // 2} of {len(DATA)} bytes"):
        download(spec, weights, progress=False)
    assert files_in(weights) == []
    # with a hash the short file fails its check, and is gone too
    hashed = url_spec("drop2", f"{server}/drop.pth", "drop2.pth", sha256=SHA)
    with pytest.raises(DownloadError, match="stopped at|wrong sha256"):
        download(hashed, weights, progress=False)
    assert files_in(weights) == []


def test_reset_connection_leaves_no_partial_file(env, server):
    weights = env / "weights"
    spec = url_spec("reset", f"{server}/reset.pth", "reset.pth", sha256=SHA)
    with pytest.raises(DownloadError, match="reset|stopped at|failed|wrong sha256"):
        download(spec, weights, progress=False)
    assert files_in(weights) == []


def test_cli_download_names_and_all(env, server, monkeypatch, capsys):
    import ulrzoo.cli.weights as cli

    good = url_spec("good", f"{server}/good.pth", f"good-{SHA[:8]}.pth", hash_in_name=True)
    bad = url_spec("bad", f"{server}/bad.pth", "bad.pth", sha256=WRONG)
    manual = WeightSpec("manual", ("m.pth",), "by hand", "tests", "ask the authors")
    registry = {s.key: s for s in (good, bad, manual)}
    monkeypatch.setattr(cli, "REGISTRY", registry)
    monkeypatch.setattr(cli, "spec_for", registry.__getitem__)
    weights = env / "weights"
    over = [f"paths.weights_dir={weights}"]

    assert cli.main(["download", "good", *over]) == 0
    assert f"[fetched]  good: {weights / good.files[0]}" in capsys.readouterr().out
    assert cli.main(["download", "good", *over]) == 0   # present: not fetched again
    assert capsys.readouterr().out.startswith("[present]  good")

    assert cli.main(["download", "bad", *over]) == 1   # one key: its error is the one line
    err = capsys.readouterr().err.splitlines()[-1]   # above it: the progress bar
    assert err.startswith("error: bad: wrong sha256") and WRONG in err and SHA in err
    assert cli.main(["download", "--all", *over]) == 1   # the old flag, translated
    captured = capsys.readouterr()
    assert "[present]  good" in captured.out and "[by hand]  manual: ask the authors" in captured.out
    assert "[failed]   bad: wrong sha256" in captured.err and "--all is deprecated" in captured.err
    assert "summary: 1 present or fetched, 1 failed, 1 to get by hand" in captured.out
    assert files_in(weights) == [good.files[0]]
    assert cli.main(["download", *over]) == 2   # neither keys nor all=true


def test_hf_entry_goes_to_the_hf_cache_and_is_checked_against_the_hub_hash(env, monkeypatch):
    import huggingface_hub

    spec = WeightSpec("hfthing", ("thing.pth",), "hf test", "tests", "https://huggingface.co/org/thing",
                      hf_repo="org/thing", hf_files=("model.safetensors",))
    served = {"data": DATA, "name": SHA}

    def fake_hf_hub_download(repo_id, filename, cache_dir):   # the hub's cache layout, as huggingface_hub writes it
        repo = Path(cache_dir) / ("models--" + repo_id.replace("/", "--"))
        blob = repo / "blobs" / served["name"]
        blob.parent.mkdir(parents=True, exist_ok=True)
        blob.write_bytes(served["data"])
        link = repo / "snapshots" / ("a" * 40) / filename
        link.parent.mkdir(parents=True, exist_ok=True)
        link.unlink(missing_ok=True)
        link.symlink_to(os.path.relpath(blob, link.parent))
        (repo / "refs").mkdir(exist_ok=True)
        (repo / "refs" / "main").write_text("a" * 40)
        return str(link)

    monkeypatch.setattr(huggingface_hub, "hf_hub_download", fake_hf_hub_download)
    fetched = download(spec, env / "weights", progress=False)
    assert lookup.hf_hub_cache() in fetched.path.parents and fetched.sha256 == SHA and "hub's sha256" in fetched.checked
    assert lookup.locate(spec, env / "weights").where == "Hugging Face cache"

    served.update(data=DATA[:100])   # the blob's name (the hub's sha256) no longer matches its bytes
    spec2 = WeightSpec("hfthing2", ("thing2.pth",), "hf test", "tests", "x", hf_repo="org/thing2",
                       hf_files=("model.safetensors",))
    with pytest.raises(DownloadError, match=f"expected {SHA}, got {hashlib.sha256(DATA[:100]).hexdigest()}"):
        download(spec2, env / "weights", progress=False)
    assert lookup.locate(spec2, env / "weights") is None
    assert not list((lookup.hf_hub_cache() / "models--org--thing2").rglob("*.safetensors"))


def test_only_the_download_module_downloads():
    # runs stay offline: the download calls appear in ulrzoo/weights/download.py alone
    package = Path(__file__).resolve().parents[2] / "ulrzoo"
    callers = set()
    for path in package.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            name = node.attr if isinstance(node, ast.Attribute) else node.id if isinstance(node, ast.Name) else None
            if name in ("download_url_to_file", "hf_hub_download", "snapshot_download", "load_state_dict_from_url"):
                callers.add(str(path.relative_to(package)))
    assert callers == {"weights/download.py"}
