# The offline OCR reader (rapidocr, bundled models). _target_: the class that implements the evaluator.
_target_: ulrzoo.privacy.ocr.OCRReader
text_score: 0.5   # lowest recognition confidence a line needs
det_side: 384     # the detector's input side
