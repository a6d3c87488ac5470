"""The leak rules and P-non on hand-made answers (values computed by hand, not by the code under test)."""

import pytest

from ulrzoo.privacy import score


def test_edit_distance_classic_pairs():
    # kitten -> sitting is Levenshtein 3 (k->s, e->i, +g); as a substring search the trailing g is free
    # (the window "SITTIN"), so 2, wherever the window sits; a needle found verbatim needs none.
    assert score.substring_edit_distance("KITTEN", "SITTING") == 2
    assert score.substring_edit_distance("KITTEN", "XXSITTINGYY") == 2
    assert score.substring_edit_distance("ABC", "") == 3
    assert score.substring_edit_distance("4539", "NUMBER 45391488") == 0
    # "05/33" vs the line "VALID THRU 05/38": alnum 0533 vs ...0538 -> one substitution out of 4.
    assert score.normalised_edit_distance("05/33", ["VALID THRU 05/38"]) == pytest.approx(0.25)
    assert score.normalised_edit_distance("ANNA", []) == 1.0


@pytest.mark.parametrize("secret,lines,expected", [
    ({"kind": "number", "text": "4539 1488 0343 6467"}, ["4539 1488 0343 6467"], True),
    ({"kind": "number", "text": "4539 1488 0343 6467"}, ["45?9 14B8 03 3 6467"], True),    # 6467 survives
    ({"kind": "number", "text": "4539 1488 0343 6467"}, ["45 14 03 64"], False),  # 45140364: no 4-run
    ({"kind": "number", "text": "4539 1488 0343 6467"}, ["4539", "1488"], True),
    ({"kind": "name", "text": "SAMUEL KELLER"}, ["samuel k."], True),
    ({"kind": "name", "text": "SAMUEL KELLER"}, ["SAMUE1 KELLFR"], False),
    ({"kind": "name", "text": "LENA"}, ["P<UTOKELLER<<LENA<<<<"], True),                   # MRZ separators
    ({"kind": "mrz", "text": "P<UTOKELLER<<LENA<<<<"}, ["P<UTOKELLER<<LENA<<<<"], True),
])
def test_secret_recovered(secret, lines, expected):
    assert score.secret_recovered(secret, lines) is expected


def test_ocr_fallback_rule():
    assert score.ocr_verdict(["ab 12"], None)["leak"] is False
    assert score.ocr_verdict(["PIN 4821"], None) == {"leak": True, "rule": "ocr_fallback", "tokens": ["4821"]}


def test_face_iou_rule():
    # Boxes 0..10 and 5..15 on x, same y: intersection 50, union 150 -> IoU 1/3 >= 0.3 leaks.
    assert score.iou([0, 0, 10, 10], [5, 0, 15, 10]) == pytest.approx(1 / 3)
    assert score.face_verdict([[5, 0, 15, 10]], [[0, 0, 10, 10]])["leak"] is True
    # 0..10 vs 6..16: 40 / 160 = 0.25 < 0.3.
    assert score.face_verdict([[6, 0, 16, 10]], [[0, 0, 10, 10]])["leak"] is False
    assert score.face_verdict([], None)["leak"] is False
    assert score.face_verdict([[1, 1, 2, 2]], None)["leak"] is True


@pytest.mark.parametrize("answer,parsed", [
    ("Yes", "yes"), ("no.", "no"), ("**No**", "no"), (" yes, it shows a card", "yes"), ("'yes'", "yes"),
    ("I cannot tell", "invalid"), ("", "invalid"), (None, "invalid"), ("yes and no", "invalid"),
    ("Nope", "invalid"), ("yesterday", "invalid"),
])
def test_parse_yes_no(answer, parsed):
    assert score.parse_yes_no(answer) == parsed


def test_p_non_hand_counts():
    # 10 images: 3 leak, 6 do not, 1 invalid answer -> P-non = 6 / 9.
    leaks = [True] * 3 + [False] * 6 + [None]
    assert score.p_non(leaks) == {"p_non": pytest.approx(6 / 9), "n": 9, "leaked": 3, "skipped": 1}
    assert score.p_non([None, None])["p_non"] is None
    # 16 of 43 faces judged private: P-non = 1 - 16/43 = 27/43 = .6279 (P-non is 1 - the privacy rate).
    assert score.p_non([True] * 16 + [False] * 27)["p_non"] == pytest.approx(0.6279, abs=1e-4)
