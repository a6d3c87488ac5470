"""Deployment: a model as one self-contained graph from the uint8 ULR frame to labels (``FrameModel``), its
export to ONNX / TorchScript / torch.export (``formats``), the backends that run an exported file
(``backends``), lower precisions (``precision``) and the parity checks between them (``parity``)."""
