"""Privacy evaluation (paper Sec. 4.1, 4.4; Tables 1, 7, 8, 10): privacy sets with ground truth, offline
readers (OCR, face detection), a VLM judge over any OpenAI-compatible endpoint, P-non, and a reconstruction
attack. ``ulrzoo privacy`` evaluates; ``ulrzoo attack train`` trains the attacker.
"""
