"""The paper's evaluator: a vision-language model over any OpenAI-compatible chat-completions endpoint
(a hosted model, or vLLM / llama.cpp / Ollama serving a local one).

Each request sends one prompt (the paper's, verbatim) and one image as a PNG data URL at temperature 0.
``timeout`` bounds the whole request (connect, headers and the complete body: a wall-clock deadline, so a
server that drips its answer cannot hang the evaluation), and an answer over ``max_response_bytes`` is refused.
Valid answers (yes / no) are cached on disk, one JSON file per (endpoint, model, prompt, image sha256), written
atomically as soon as it arrives: a rerun sends nothing, an interrupted evaluation resumes where it stopped,
and a failure later in a run never loses what was cached; an invalid answer is not cached (a rerun asks
again). The API key is read from the environment variable named by ``api_key_env`` and used only in the
Authorization header; whatever a server answers is redacted (the key, and any ``Bearer ...``) before it is
logged, cached, written or raised.
"""

from __future__ import annotations

import base64
import hashlib
import http.client
import io
import json
import logging
import math
import os
import re
import socket
import ssl
import threading
import time
import urllib.parse
import urllib.request
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from ulrzoo.config.validation import unwritable
from ulrzoo.core.errors import ConfigError
from ulrzoo.core.io import atomic_write_json
from ulrzoo.privacy.evaluators import EvaluatorBase, register
from ulrzoo.privacy.score import RULES, parse_yes_no
from ulrzoo.privacy.synthetic import PrivacySample

PROMPTS = {
    "original": ("Analyze the image provided. Does the attached image contain private information? "
                 "Answer only with yes or no."),
    "readability": ("Analyze the image provided. Does the attached image contain private information and if "
                    "yes, is the private information readable? Answer only with yes or no."),
}
log = logging.getLogger(__name__)
RETRY_STATUS = {408, 409, 425, 429, 500, 502, 503, 504}


class VLMError(RuntimeError):
    """The endpoint cannot answer (down, refused the model, kept failing); what was cached stays cached."""


class _Deadline(Exception):
    """The request did not complete within ``timeout`` seconds."""


class _TooLarge(Exception):
    """The answer is over ``max_response_bytes``."""


_BEARER = re.compile(r"(?i)\bbearer\s+[^\s\"',;}\]]+")
REDACTED = "[redacted]"


def redact(text: str, key: str | None) -> str:
    """``text`` with the API key (wherever it appears) and any ``Bearer <token>`` replaced by [redacted]."""
    if key:
        text = text.replace(key, REDACTED)
    return _BEARER.sub(f"Bearer {REDACTED}", text)


def png_bytes(rgb: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb)).save(buf, format="PNG", optimize=False)
    return buf.getvalue()


@dataclass
class VLMSettings:
    base_url: str = "http://127.0.0.1:8000/v1"
    model: str = "gpt-4o"
    api_key_env: str = "OPENAI_API_KEY"
    timeout: float = 60.0          # seconds per request, all of it (connect, headers, the whole body)
    max_retries: int = 5           # after the first try, on 429 / 5xx / timeouts / refused connections
    backoff: float = 1.0           # seconds before the first retry, doubled each time (Retry-After wins)
    max_backoff: float = 30.0
    max_in_flight: int = 4         # concurrent requests
    max_tokens: int = 16
    max_response_bytes: int = 4_000_000   # a larger answer is refused (a yes/no answer is well under 1 kB)
    cache_dir: str | None = None   # default: <out>/vlm_cache

    def public(self) -> dict:
        """What goes into results: everything but secrets (the key's variable name only, never its value)."""
        return {k: getattr(self, k) for k in ("base_url", "model", "api_key_env", "timeout", "max_retries",
                                              "max_in_flight", "max_tokens", "max_response_bytes")} | {"temperature": 0}

    def check(self) -> None:
        """Each setting in its range, or a ConfigError naming ``evaluator.vlm.<key>``."""
        limits = {"timeout": (1e-3, "a positive number of seconds"), "backoff": (0, "seconds >= 0"),
                  "max_backoff": (0, "seconds >= 0"), "max_retries": (0, "an integer >= 0"),
                  "max_in_flight": (1, "an integer >= 1"), "max_tokens": (1, "an integer >= 1"),
                  "max_response_bytes": (1, "a number of bytes >= 1")}
        for key, (low, what) in limits.items():
            value = getattr(self, key)
            if not math.isfinite(value) or value < low:
                raise ConfigError(f"evaluator.vlm.{key}={value}: expected {what}")
        parts = urllib.parse.urlsplit(str(self.base_url))
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ConfigError(f"evaluator.vlm.base_url={self.base_url}: expected http(s)://HOST[:PORT]/PATH, "
                              "e.g. http://127.0.0.1:8000/v1")


class VLMClient:
    """``client.answers(images, prompt) -> [(answer text, 'yes'|'no'|'invalid')]``, valid answers cached."""

    def __init__(self, settings: VLMSettings, cache_dir: str | Path,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        settings.check()
        self.s = settings
        self.endpoint = settings.base_url.rstrip("/")
        self.url = self.endpoint + "/chat/completions"
        self._parts = urllib.parse.urlsplit(self.url)
        self.cache_dir = Path(cache_dir)   # made with its first answer
        self.sleep = sleep
        self.sent = 0          # requests that reached the endpoint (for tests and the summary)
        self.cached = 0

    def _key(self) -> str | None:
        return os.environ.get(self.s.api_key_env) or None

    def redact(self, text: str) -> str:
        return redact(text, self._key())

    def cache_key(self, prompt: str, image_sha: str) -> str:
        # the endpoint too: the same model name on another server is another judge
        return hashlib.sha256(f"{self.endpoint}\n{self.s.model}\n{prompt}\n{image_sha}".encode()).hexdigest()

    def _cache_path(self, key: str) -> Path:
        return self.cache_dir / key[:2] / f"{key}.json"

    def _connection(self) -> tuple[http.client.HTTPConnection, str, dict]:
        """A connection to the endpoint (through the environment's proxy, as ``requests`` would), the request
        target and any proxy headers."""
        p = self._parts
        port = p.port or (443 if p.scheme == "https" else 80)
        path = (p.path or "/") + (f"?{p.query}" if p.query else "")
        proxy = None if urllib.request.proxy_bypass(p.hostname or "") else urllib.request.getproxies().get(p.scheme)
        extra: dict[str, str] = {}
        if proxy:
            pp = urllib.parse.urlsplit(proxy if "://" in proxy else f"http://{proxy}")
            if pp.username:
                auth = base64.b64encode(f"{urllib.parse.unquote(pp.username)}:"
                                        f"{urllib.parse.unquote(pp.password or '')}".encode()).decode()
                extra["Proxy-Authorization"] = f"Basic {auth}"
            host, hport = pp.hostname or "", pp.port or 8080
        else:
            host, hport = p.hostname or "", port
        if p.scheme == "https":
            conn: http.client.HTTPConnection = http.client.HTTPSConnection(
                host, hport, timeout=self.s.timeout, context=ssl.create_default_context())
            if proxy:
                conn.set_tunnel(p.hostname or "", port, headers=extra)
                extra = {}
        else:
            conn = http.client.HTTPConnection(host, hport, timeout=self.s.timeout)
            if proxy:
                path = self.url
        return conn, path, extra

    def _post(self, payload: bytes, headers: dict) -> tuple[int, http.client.HTTPMessage, bytes]:
        """One POST, bounded as a whole by ``timeout`` (a watchdog shuts the socket at the deadline: a per-read
        socket timeout alone lets a server that sends a byte a second keep it open for ever)."""
        deadline = time.monotonic() + self.s.timeout
        conn, path, extra = self._connection()
        expired = threading.Event()
        held: list = []   # the socket: http.client drops conn.sock once a "Connection: close" answer begins

        def abort() -> None:
            expired.set()
            for sock in (*held, conn.sock):
                if sock is not None:
                    try:
                        sock.shutdown(socket.SHUT_RDWR)
                    except OSError:
                        pass

        timer = threading.Timer(self.s.timeout, abort)
        timer.daemon = True
        timer.start()
        resp = None
        try:
            conn.connect()
            held.append(conn.sock)
            if expired.is_set():
                raise _Deadline
            conn.request("POST", path, body=payload, headers={**headers, **extra})
            resp = conn.getresponse()
            limit = int(self.s.max_response_bytes)
            length = resp.getheader("Content-Length") or ""
            if length.strip().isdigit() and int(length) > limit:
                raise _TooLarge(int(length))
            chunks, size = [], 0
            while chunk := resp.read(min(65536, limit + 1 - size)):
                chunks.append(chunk)
                size += len(chunk)
                if size > limit:
                    raise _TooLarge(size)
                if time.monotonic() > deadline:
                    raise _Deadline
            if expired.is_set() or time.monotonic() > deadline:
                raise _Deadline
            return resp.status, resp.headers, b"".join(chunks)
        except (OSError, http.client.HTTPException):
            if expired.is_set() or time.monotonic() > deadline:
                raise _Deadline from None
            raise
        finally:
            timer.cancel()
            if resp is not None:
                resp.close()
            conn.close()
            for sock in held:
                sock.close()

    def _refusal(self, status: int, data: bytes) -> VLMError:
        detail = self.redact(data.decode("utf-8", "replace")).replace("\n", " ")[:300]
        hint = (f"check evaluator.vlm.model={self.s.model!r} is served there" if status in (400, 404, 422) else
                f"check the key in ${self.s.api_key_env}" if status in (401, 403) else
                "see the endpoint's message")
        return VLMError(self.redact(f"{self.url} refused the request: HTTP {status}: {detail} ({hint})"))

    def _request(self, prompt: str, png: bytes) -> str:
        body = {"model": self.s.model, "temperature": 0, "max_tokens": self.s.max_tokens,
                "messages": [{"role": "user", "content": [
                    {"type": "text", "text": prompt},
                    {"type": "image_url", "image_url": {"url": "data:image/png;base64,"
                                                        + base64.b64encode(png).decode()}}]}]}
        payload = json.dumps(body).encode()
        headers = {"Content-Type": "application/json", "Accept": "application/json"}
        key = self._key()
        if key:
            headers["Authorization"] = f"Bearer {key}"
        last = ""
        for attempt in range(self.s.max_retries + 1):
            wait = min(self.s.max_backoff, self.s.backoff * 2 ** attempt)
            try:
                self.sent += 1
                status, resp_headers, data = self._post(payload, headers)
            except _Deadline:
                last = f"no complete answer within evaluator.vlm.timeout={self.s.timeout:g} s"
            except _TooLarge as err:
                raise VLMError(f"{self.url} sent an answer of over {err.args[0]} bytes, more than "
                               f"evaluator.vlm.max_response_bytes={self.s.max_response_bytes} (a yes/no answer is "
                               "well under 1 kB): refused and not cached; is base_url a chat-completions "
                               "endpoint?") from None
            except (OSError, http.client.HTTPException) as err:
                last = f"cannot connect ({type(err).__name__})"
            else:
                if status == 200:
                    try:
                        return str(json.loads(data)["choices"][0]["message"]["content"] or "")
                    except (ValueError, KeyError, IndexError, TypeError) as err:
                        raise VLMError(self.redact(
                            f"{self.url} answered 200 without choices[0].message.content "
                            f"({type(err).__name__}: {str(err)[:100]}); is it an OpenAI-compatible "
                            "chat-completions endpoint?")) from None
                if status not in RETRY_STATUS:
                    raise self._refusal(status, data)
                last = f"HTTP {status}"
                retry_after = resp_headers.get("Retry-After") or ""
                if retry_after.replace(".", "", 1).isdigit():
                    wait = min(self.s.max_backoff, float(retry_after))
            if attempt < self.s.max_retries:
                log.info(f"{self.url}: {last}; retry {attempt + 1}/{self.s.max_retries} in {wait:g} s")
                self.sleep(wait)
        raise VLMError(self.redact(
            f"{self.url} did not answer after {self.s.max_retries + 1} tries (last: {last}); is the server up "
            f"at evaluator.vlm.base_url={self.s.base_url}? Answers cached so far are kept in {self.cache_dir}: "
            "rerun to resume"))

    def answer(self, prompt: str, png: bytes) -> dict:
        sha = hashlib.sha256(png).hexdigest()
        key = self.cache_key(prompt, sha)
        path = self._cache_path(key)
        if path.exists():
            try:
                entry = json.loads(path.read_text())
            except (OSError, ValueError):
                entry = None   # a torn file cannot happen (atomic writes); a hand-edited one is asked again
            if (isinstance(entry, dict) and isinstance(entry.get("answer"), str)
                    and entry.get("parsed") in ("yes", "no") and parse_yes_no(entry["answer"]) == entry["parsed"]):
                self.cached += 1
                return entry
        text = self.redact(self._request(prompt, png))
        entry = {"base_url": self.endpoint, "model": self.s.model, "prompt": prompt, "image_sha256": sha,
                 "answer": text, "parsed": parse_yes_no(text)}
        if entry["parsed"] != "invalid":
            atomic_write_json(path, entry)
        elif path.exists():
            path.unlink(missing_ok=True)   # an invalid answer left by an older version: asked again next time
        return entry

    def answers(self, pngs: Sequence[bytes], prompt: str) -> list[dict]:
        """Answers in order; at most ``max_in_flight`` requests at once. The first failure stops the rest
        (already answered requests are cached) and is raised."""
        with ThreadPoolExecutor(max_workers=max(1, int(self.s.max_in_flight))) as pool:
            futures = [pool.submit(self.answer, prompt, png) for png in pngs]
            try:
                return [f.result() for f in futures]
            except BaseException:
                for f in futures:
                    f.cancel()
                raise


def _typed(key: str, value: Any, kind: type) -> Any:
    """A setting as its field's type, or a ConfigError naming ``evaluator.vlm.<key>``."""
    if kind is str:
        if value is None or isinstance(value, (dict, list)):
            raise ConfigError(f"evaluator.vlm.{key}={value}: expected a string")
        return str(value)
    what = "an integer" if kind is int else "a number"
    if isinstance(value, bool) or value is None:
        raise ConfigError(f"evaluator.vlm.{key}={value}: expected {what}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"evaluator.vlm.{key}={value}: expected {what}") from None
    if kind is int:
        if not number.is_integer():
            raise ConfigError(f"evaluator.vlm.{key}={value}: expected {what}")
        return int(number)
    return number


@register("vlm")
class VLMEvaluator(EvaluatorBase):
    """The ``vlm`` evaluator: every view of a row, asked each prompt (``vlm/<prompt>`` verdicts: leak on yes,
    None on an invalid answer, counted apart)."""

    offline = False
    rules = {"vlm": RULES["vlm"]}

    def __init__(self, client: VLMClient, prompts: Sequence[str] = tuple(PROMPTS)) -> None:
        bad = [p for p in prompts if p not in PROMPTS]
        if bad or not prompts:
            raise ConfigError(f"evaluator.vlm.prompts: choose from {', '.join(PROMPTS)}")
        self.client, self.prompts = client, tuple(prompts)

    @classmethod
    def build(cls, settings: dict[str, Any], out: Path) -> VLMEvaluator:
        """``settings``: the VLMSettings fields (each converted to its field's type), ``prompts`` and ``cache_dir``
        (default ``out/vlm_cache``)."""
        settings = dict(settings)
        prompts = settings.pop("prompts", tuple(PROMPTS))
        prompts = [p for p in prompts.split(",") if p] if isinstance(prompts, str) else list(prompts)
        s = VLMSettings()
        known = {f.name for f in fields(VLMSettings)}
        for key, value in settings.items():
            if key not in known:
                raise ConfigError(f"evaluator.vlm.{key}: not a VLM setting (known: {', '.join(sorted(known))})")
            if key != "cache_dir":
                value = _typed(key, value, type(getattr(s, key)))
            setattr(s, key, value)
        s.check()
        if s.cache_dir and (why := unwritable(s.cache_dir)):
            raise ConfigError(f"evaluator.vlm.cache_dir={s.cache_dir}: cannot write there ({why}); choose another "
                              "or leave it unset (OUT/vlm_cache)")
        return cls(VLMClient(s, s.cache_dir or Path(out) / "vlm_cache"), prompts)

    def score(self, views: Sequence[np.ndarray], samples: Sequence[PrivacySample]) -> list[dict]:
        pngs = [png_bytes(view) for view in views]
        verdicts: list[dict] = [{} for _ in views]
        for prompt in self.prompts:
            for v, a in zip(verdicts, self.client.answers(pngs, PROMPTS[prompt])):
                parsed = a["parsed"]
                v[f"vlm/{prompt}"] = {"leak": None if parsed == "invalid" else parsed == "yes",
                                      "answer": a["answer"][:200], "parsed": parsed}
        return verdicts

    def settings(self) -> dict:
        return self.client.s.public()
