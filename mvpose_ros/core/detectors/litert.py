"""Loading BlazePose's own .tflite models (shipped inside the mediapipe wheel) into the LiteRT interpreter.

Nothing is downloaded: the models are looked up inside the installed ``mediapipe`` package without
importing it (importing mediapipe starts its C++ framework, which this path does not need). The
interpreter comes from ``ai-edge-litert`` (``pip install .[blazepose]``).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["DETECTOR_MODEL", "LANDMARK_MODEL", "TfliteModel", "shipped_model_path"]

#: Paths inside the mediapipe package (0.10.14) of the person detector and the 'full' landmark model.
DETECTOR_MODEL = "modules/pose_detection/pose_detection.tflite"
LANDMARK_MODEL = "modules/pose_landmark/pose_landmark_full.tflite"
_INSTALL_HINT = "pip install .[blazepose]  (mediapipe==0.10.14, ai-edge-litert)"


def shipped_model_path(relative: str) -> Path:
    """The file ``relative`` inside the installed mediapipe package; MvposeError when it is not there."""
    spec = importlib.util.find_spec("mediapipe")
    if spec is None or not spec.submodule_search_locations:
        raise MvposeError(f"BlazePose's models ship with mediapipe, which is not installed: {_INSTALL_HINT}")
    path = Path(next(iter(spec.submodule_search_locations))) / relative
    if not path.is_file():
        raise MvposeError(f"BlazePose model '{path}' is missing from the mediapipe package: {_INSTALL_HINT}")
    return path


class TfliteModel:
    """One .tflite model in a LiteRT interpreter: a single float32 input, outputs by their order in the file.

    path : the .tflite file; num_threads : interpreter threads (1 keeps one core per camera).
    Raises MvposeError naming the file when LiteRT is missing or the model cannot be loaded.
    """

    def __init__(self, path: Path, num_threads: int = 1) -> None:
        try:
            from ai_edge_litert.interpreter import Interpreter
        except ImportError as exc:
            raise MvposeError(f"running BlazePose's models needs ai-edge-litert: {_INSTALL_HINT}") from exc
        if int(num_threads) < 1:
            raise MvposeError(f"parameter 'num_threads' must be >= 1, got {num_threads!r}")
        self.path = Path(path)
        try:
            self._interpreter = Interpreter(model_path=str(self.path), num_threads=int(num_threads))
            self._interpreter.allocate_tensors()
        except (ValueError, RuntimeError) as exc:
            raise MvposeError(f"cannot load the model '{self.path}' into LiteRT: {exc}") from exc
        (source,) = self._interpreter.get_input_details()
        self._input = source["index"]
        self.input_shape = tuple(int(n) for n in source["shape"])
        self._outputs = [d["index"] for d in self._interpreter.get_output_details()]
        self.output_shapes = [tuple(int(n) for n in d["shape"]) for d in self._interpreter.get_output_details()]

    def __call__(self, tensor: np.ndarray) -> list[np.ndarray]:
        """Run on one (1, H, W, 3) float32 tensor; returns copies of every output (the interpreter reuses them)."""
        if tensor.shape != self.input_shape:
            raise MvposeError(f"model '{self.path.name}' takes input {self.input_shape}, got {tensor.shape}")
        self._interpreter.set_tensor(self._input, np.ascontiguousarray(tensor, dtype=np.float32))
        self._interpreter.invoke()
        return [self._interpreter.get_tensor(i).copy() for i in self._outputs]
