# The offline OCR reader (ulrzoo.privacy.ocr). _target_: the class that implements the evaluator.
# ocr leaks when any engine recovers a secret; ocr/<engine> is each engine's own verdict (own P-non, calibration).
_target_: ulrzoo.privacy.ocr.OCRReader
engines: [rapidocr, tesseract]   # evaluator.ocr.engines=rapidocr without the tesseract binary (apt-get install tesseract-ocr)
threads: 1        # each engine's threads
text_score: 0.5   # rapidocr: lowest recognition confidence a line needs
det_side: 384     # rapidocr: the detector's input side
tesseract:
  psm: 11         # page segmentation mode (11 sparse text: read the most of the built-in set of 3 / 6 / 11)
  upscale: 1      # view enlarged by this factor before reading (2: a little more recall, twice the time)
  min_conf: 0.5   # lowest word confidence kept (0-1)
  lang: eng
