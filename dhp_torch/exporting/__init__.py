"""The trained action network as ONNX or TorchScript, checked against predict()."""
