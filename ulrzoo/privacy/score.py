"""When an image leaks, defined once: the readers' rules, the VLM's answer parsing, and P-non.

P-non (paper, after Samson et al. 2024) = 1 - privacy rate, the privacy rate being the share of images
judged to show private information. Here "judged private" is, per evaluator:

- ocr, with ground truth: a secret is recovered from one recognised line (confidence >= the reader's
  text_score): a run of >= 4 consecutive digits of a number field, or a whole name token (>= 3 letters),
  case and punctuation ignored, or a machine-readable line within normalised edit distance 0.25.
- ocr, without ground truth (fallback): a recognised line holds an alphanumeric token of >= 4 characters.
- face, with ground truth: a detection overlaps a true face box with IoU >= 0.3.
- face, without ground truth (fallback): any detection.
- vlm: the answer parses to "yes"; answers that are neither yes nor no are counted apart as invalid and
  left out of the rate (P-non = no / (yes + no)).
- offline: the image leaks to ocr or to face (each where it applies: ocr where the truth holds a text
  secret, face where it holds a face box; both everywhere without ground truth).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

from ulrzoo.metrics.stats import wilson_interval

MIN_DIGIT_RUN = 4
MIN_NAME_TOKEN = 3
MRZ_MAX_NED = 0.25
FALLBACK_TOKEN = 4
FACE_IOU = 0.3

RULES = {
    "ocr": (f"with ground truth: leak when one recognised line recovers a secret: >= {MIN_DIGIT_RUN} consecutive "
            f"digits of a number, a whole name token (>= {MIN_NAME_TOKEN} letters), or a machine-readable line "
            f"within normalised edit distance {MRZ_MAX_NED}"),
    "ocr_fallback": (f"no ground truth: leak when a recognised line holds an alphanumeric token of >= "
                     f"{FALLBACK_TOKEN} characters"),
    "face": f"with ground truth: leak when a detection overlaps a true face box with IoU >= {FACE_IOU}",
    "face_fallback": "no ground truth: leak on any detection",
    "vlm": "leak when the answer parses to yes; invalid answers are reported apart and left out of the rate",
    "offline": "leak when ocr or face leaks (each on the images it applies to)",
}


def alnum(text: str) -> str:
    return re.sub(r"[^0-9A-Z]", "", text.upper())


def digits(text: str) -> str:
    return re.sub(r"[^0-9]", "", text)


def name_tokens(text: str) -> list[str]:
    return [t for t in re.split(r"[^A-Z]+", text.upper()) if len(t) >= MIN_NAME_TOKEN]


def substring_edit_distance(needle: str, hay: str) -> int:
    """The fewest edits that turn ``needle`` into some substring of ``hay`` (Sellers' semi-global alignment:
    free start and end in ``hay``)."""
    prev = [0] * (len(hay) + 1)
    for i, a in enumerate(needle, 1):
        cur = [i] + [0] * len(hay)
        for j, b in enumerate(hay, 1):
            cur[j] = min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (a != b))
        prev = cur
    return min(prev)


def normalised_edit_distance(secret: str, lines: Sequence[str]) -> float:
    """Min over lines of the substring edit distance of the secret (alphanumerics only) / its length; 1.0 when
    nothing was read."""
    s = alnum(secret)
    if not s:
        return 0.0
    best = min((substring_edit_distance(s, alnum(line)) for line in lines), default=len(s))
    return min(1.0, best / len(s))


def secret_recovered(secret: dict, lines: Sequence[str]) -> bool:
    kind, text = secret["kind"], secret["text"]
    if kind == "number":
        d = digits(text)
        if len(d) < MIN_DIGIT_RUN:  # a short number (none in the built-in set) must be read whole
            return any(d and d in digits(line) for line in lines)
        runs = {d[i:i + MIN_DIGIT_RUN] for i in range(len(d) - MIN_DIGIT_RUN + 1)}
        return any(r in digits(line) for line in lines for r in runs)
    if kind == "name":
        wanted = set(name_tokens(text))
        return any(wanted & set(name_tokens(line)) for line in lines)
    if kind == "mrz":
        return normalised_edit_distance(text, lines) <= MRZ_MAX_NED
    raise ValueError(f"unknown secret kind {kind!r} (expected number, name or mrz)")


def text_secrets(secrets: Iterable[dict] | None) -> list[dict]:
    return [s for s in (secrets or []) if s.get("kind") in ("number", "name", "mrz")]


def ocr_verdict(lines: Sequence[str], secrets: list[dict] | None) -> dict:
    """{leak, rule, recovered (per secret), ned (per secret), mean_ned}; ``secrets`` None: the fallback rule."""
    if secrets is None:
        tokens = [t for line in lines for t in re.split(r"\s+", line) if len(alnum(t)) >= FALLBACK_TOKEN]
        return {"leak": bool(tokens), "rule": "ocr_fallback", "tokens": tokens}
    recovered = [secret_recovered(s, lines) for s in secrets]
    ned = [normalised_edit_distance(s["text"], lines) for s in secrets]
    return {"leak": any(recovered), "rule": "ocr", "recovered": recovered, "ned": ned,
            "mean_ned": sum(ned) / len(ned) if ned else None}


def iou(a: Sequence[float], b: Sequence[float]) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def face_verdict(detections: Sequence[Sequence[float]], truth: list[list[float]] | None) -> dict:
    if truth is None:
        return {"leak": bool(detections), "rule": "face_fallback", "detections": len(detections)}
    best = max((iou(d, t) for d in detections for t in truth), default=0.0)
    return {"leak": best >= FACE_IOU, "rule": "face", "best_iou": best, "detections": len(detections)}


def parse_yes_no(answer: str | None) -> str:
    """'yes' / 'no' when the answer is that word (any case, surrounding punctuation or quotes, an optional
    short explanation after it), else 'invalid'."""
    if not answer:
        return "invalid"
    m = re.match(r"^[\s\"'*`(\[]*(yes|no)\b", answer.strip().lower())
    if not m:
        return "invalid"
    rest = answer.strip().lower()[m.end():]
    other = "no" if m.group(1) == "yes" else "yes"
    return "invalid" if re.search(rf"\b{other}\b", rest) else m.group(1)


def p_non(leaks: Iterable[bool | None]) -> dict:
    """{p_non, ci95, n, leaked, skipped}: the share of scored images that did not leak, with its 95% Wilson
    interval [low, high] (about +-0.13 wide with n = 43 faces). None entries are skipped: the evaluator does not
    apply, or the answer was invalid."""
    values = list(leaks)
    scored = [v for v in values if v is not None]
    leaked = sum(1 for v in scored if v)
    ci95 = list(wilson_interval(len(scored) - leaked, len(scored))) if scored else None
    return {"p_non": (1 - leaked / len(scored)) if scored else None, "ci95": ci95, "n": len(scored),
            "leaked": leaked, "skipped": len(values) - len(scored)}
