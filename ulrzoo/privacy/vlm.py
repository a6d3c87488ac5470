"""The paper's evaluator: a vision-language model over any OpenAI-compatible chat-completions endpoint
(a hosted model, or vLLM / llama.cpp / Ollama serving a local one).

Each request sends one prompt (the paper's, verbatim) and one image as a PNG data URL at temperature 0.
Answers are cached on disk, one JSON file per (endpoint model, prompt, image sha256), written atomically
as soon as it arrives: a rerun sends nothing, an interrupted evaluation resumes where it stopped, and a
failure later in a run never loses what was cached. The API key is read from the environment variable
named by ``api_key_env`` and used only in the Authorization header; it is never logged, cached or raised.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import logging
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import requests
from PIL import Image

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


def png_bytes(rgb: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb)).save(buf, format="PNG", optimize=False)
    return buf.getvalue()


@dataclass
class VLMSettings:
    base_url: str = "http://127.0.0.1:8000/v1"
    model: str = "gpt-4o"
    api_key_env: str = "OPENAI_API_KEY"
    timeout: float = 60.0          # seconds per request
    max_retries: int = 5           # after the first try, on 429 / 5xx / timeouts / refused connections
    backoff: float = 1.0           # seconds before the first retry, doubled each time (Retry-After wins)
    max_backoff: float = 30.0
    max_in_flight: int = 4         # concurrent requests
    max_tokens: int = 16
    cache_dir: str | None = None   # default: <out>/vlm_cache

    def public(self) -> dict:
        """What goes into results: everything but secrets (the key's variable name only, never its value)."""
        return {k: getattr(self, k) for k in ("base_url", "model", "api_key_env", "timeout", "max_retries",
                                              "max_in_flight", "max_tokens")} | {"temperature": 0}


class VLMClient:
    """``client.answers(images, prompt) -> [(answer text, 'yes'|'no'|'invalid')]``, cached."""

    def __init__(self, settings: VLMSettings, cache_dir: str | Path,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.s = settings
        self.url = settings.base_url.rstrip("/") + "/chat/completions"
        self.cache_dir = Path(cache_dir)
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        self.sleep = sleep
        self.sent = 0          # requests that reached the endpoint (for tests and the summary)
        self.cached = 0
        self._session = requests.Session()

    def _key(self) -> str | None:
        return os.environ.get(self.s.api_key_env) or None

    def cache_key(self, prompt: str, image_sha: str) -> str:
        return hashlib.sha256(f"{self.s.model}\n{prompt}\n{image_sha}".encode()).hexdigest()

    def _cache_path(self, key: str) -> Path:
        return self.cache_dir / key[:2] / f"{key}.json"

    def _request(self, prompt: str, png: bytes) -> str:
        body = {"model": self.s.model, "temperature": 0, "max_tokens": self.s.max_tokens,
                "messages": [{"role": "user", "content": [
                    {"type": "text", "text": prompt},
                    {"type": "image_url", "image_url": {"url": "data:image/png;base64,"
                                                        + base64.b64encode(png).decode()}}]}]}
        headers = {"Content-Type": "application/json"}
        key = self._key()
        if key:
            headers["Authorization"] = f"Bearer {key}"
        last = ""
        for attempt in range(self.s.max_retries + 1):
            wait = min(self.s.max_backoff, self.s.backoff * 2 ** attempt)
            try:
                self.sent += 1
                r = self._session.post(self.url, json=body, headers=headers, timeout=self.s.timeout)
            except requests.Timeout:
                last = f"no answer within {self.s.timeout:g} s"
            except requests.ConnectionError as err:
                last = f"cannot connect ({type(err).__name__})"
            else:
                if r.status_code == 200:
                    try:
                        return str(r.json()["choices"][0]["message"]["content"] or "")
                    except (ValueError, KeyError, IndexError, TypeError) as err:
                        raise VLMError(f"{self.url} answered 200 without choices[0].message.content ({err}); "
                                       "is it an OpenAI-compatible chat-completions endpoint?") from None
                if r.status_code not in RETRY_STATUS:
                    detail = r.text[:300].replace("\n", " ")
                    hint = (f"check evaluator.vlm.model={self.s.model!r} is served there"
                            if r.status_code in (400, 404, 422) else
                            f"check the key in ${self.s.api_key_env}" if r.status_code in (401, 403) else
                            "see the endpoint's message")
                    raise VLMError(f"{self.url} refused the request: HTTP {r.status_code}: {detail} ({hint})")
                last = f"HTTP {r.status_code}"
                retry_after = r.headers.get("Retry-After")
                if retry_after and retry_after.replace(".", "", 1).isdigit():
                    wait = min(self.s.max_backoff, float(retry_after))
            if attempt < self.s.max_retries:
                log.info(f"{self.url}: {last}; retry {attempt + 1}/{self.s.max_retries} in {wait:g} s")
                self.sleep(wait)
        raise VLMError(f"{self.url} did not answer after {self.s.max_retries + 1} tries (last: {last}); is the "
                       f"server up at evaluator.vlm.base_url={self.s.base_url}? Answers cached so far are kept "
                       f"in {self.cache_dir}: rerun to resume")

    def answer(self, prompt: str, png: bytes) -> dict:
        sha = hashlib.sha256(png).hexdigest()
        key = self.cache_key(prompt, sha)
        path = self._cache_path(key)
        if path.exists():
            try:
                entry = json.loads(path.read_text())
                self.cached += 1
                return entry
            except (OSError, ValueError):
                pass   # a torn file cannot happen (atomic writes); a hand-edited one is asked again
        text = self._request(prompt, png)
        entry = {"model": self.s.model, "prompt": prompt, "image_sha256": sha, "answer": text,
                 "parsed": parse_yes_no(text)}
        atomic_write_json(path, entry)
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
            if value is not None and key != "cache_dir":
                value = type(getattr(s, key))(value)
            setattr(s, key, value)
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
