# The offline face-identity reader (dlib's face-recognition ResNet; weights inside face-recognition-models).
_target_: ulrzoo.privacy.face_id.FaceIdentityReader
pad: 0.5            # margin kept around the ground-truth face box, as a fraction of its side
side: 150           # the box's longer side after resizing, where landmarks and the aligned chip are taken
chip_padding: 0.25  # dlib's padding of the aligned 150 px chip
jitter: 0           # random jitters averaged into a descriptor (each one costs a ResNet pass)
