# The offline face detector (OpenCV Haar cascade).
_target_: ulrzoo.privacy.face.FaceDetector
min_neighbors: 5   # votes a detection needs
