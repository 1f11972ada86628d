"""Typed API of fringecast (the native module re-exported by the package)."""

from os import PathLike
from types import TracebackType
from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple, Type, Union, final

from typing_extensions import Self

import numpy as np
import numpy.typing as npt

from ._errors import FileError as FileError
from ._errors import FringecastError as FringecastError
from ._errors import InvalidInputError as InvalidInputError
from ._errors import StreamError as StreamError
from ._errors import StreamTimeout as StreamTimeout

__all__ = [
    "Calibration",
    "Capture",
    "FileError",
    "Frame",
    "FringecastError",
    "HAS_OPENCV",
    "HAS_VIDEO",
    "InvalidInputError",
    "Live",
    "PatternSet",
    "Sensor",
    "SimFrame",
    "StreamError",
    "StreamTimeout",
    "Video",
    "decode_correspondence",
    "decode_frame",
    "read_xyz_npy",
    "simulate",
    "xyz_npy_bytes",
]

_Path = Union[str, "PathLike[str]"]
_Images = Union[
    npt.NDArray[np.uint8],
    npt.NDArray[np.uint16],
    Sequence[npt.NDArray[np.uint8]],
    Sequence[npt.NDArray[np.uint16]],
]
# a matrix of an import: numbers (nested sequences or an array) or a text matrix file's path
_Matrix = Union[_Path, npt.ArrayLike]
_Size = Tuple[int, int]

@final
class Calibration:
    """A camera + projector calibration (calibration.json / rig.json)."""

    @staticmethod
    def load(
        path: _Path,
        *,
        keys: Optional[Dict[str, str]] = None,
        camera_size: Optional[_Size] = None,
        projector_size: Optional[_Size] = None,
    ) -> Calibration: ...
    @staticmethod
    def from_json(text: str) -> Calibration: ...
    @staticmethod
    def from_opencv_yaml(
        text: str,
        *,
        keys: Optional[Dict[str, str]] = None,
        camera_size: Optional[_Size] = None,
        projector_size: Optional[_Size] = None,
    ) -> Calibration: ...
    @staticmethod
    def import_opencv(
        path: _Path,
        *,
        keys: Optional[Dict[str, str]] = None,
        camera_size: Optional[_Size] = None,
        projector_size: Optional[_Size] = None,
        convention: str = "camera-to-projector",
        unit_mm: float = 1.0,
        depth_range: Optional[Tuple[float, float]] = None,
    ) -> Calibration: ...
    @staticmethod
    def import_matrices(
        camera_matrix: _Matrix,
        projector_matrix: _Matrix,
        *,
        camera_size: _Size,
        projector_size: _Size,
        camera_distortion: Optional[_Matrix] = None,
        projector_distortion: Optional[_Matrix] = None,
        rotation: Optional[_Matrix] = None,
        translation: Optional[_Matrix] = None,
        pose: Optional[_Matrix] = None,
        camera_pose: Optional[_Matrix] = None,
        projector_pose: Optional[_Matrix] = None,
        convention: str = "camera-to-projector",
        unit_mm: float = 1.0,
        depth_range: Optional[Tuple[float, float]] = None,
    ) -> Calibration: ...
    @staticmethod
    def import_projections(
        camera_projection: _Matrix,
        projector_projection: _Matrix,
        *,
        camera_size: _Size,
        projector_size: _Size,
        camera_distortion: Optional[_Matrix] = None,
        projector_distortion: Optional[_Matrix] = None,
        unit_mm: float = 1.0,
        depth_range: Optional[Tuple[float, float]] = None,
    ) -> Calibration: ...
    @staticmethod
    def virtual_rig() -> Calibration: ...
    def to_json(self) -> str: ...
    def to_opencv_yaml(self) -> str: ...
    def save(self, path: _Path) -> None: ...
    @property
    def camera_matrix(self) -> npt.NDArray[np.float64]: ...
    @property
    def projector_matrix(self) -> npt.NDArray[np.float64]: ...
    @property
    def camera_distortion(self) -> npt.NDArray[np.float64]: ...
    @property
    def projector_distortion(self) -> npt.NDArray[np.float64]: ...
    @property
    def rotation(self) -> npt.NDArray[np.float64]: ...
    @property
    def translation(self) -> npt.NDArray[np.float64]: ...
    @property
    def camera_size(self) -> Tuple[int, int]: ...
    @property
    def projector_size(self) -> Tuple[int, int]: ...
    @property
    def depth_range(self) -> Optional[Tuple[float, float]]: ...

@final
class PatternSet:
    """A projector pattern set (the `patterns` object of capture.json)."""

    @staticmethod
    def two_frequency(
        width: int = 1140, height: int = 912, axis: str = "x", t1: float = 36.0, t2: float = 380.0
    ) -> PatternSet: ...
    @staticmethod
    def from_json(text: str) -> PatternSet: ...
    def to_json(self) -> str: ...
    @property
    def image_count(self) -> int: ...
    @property
    def projector_size(self) -> Tuple[int, int]: ...
    def render(self) -> npt.NDArray[np.uint8]: ...

@final
class Capture:
    """A capture folder (capture.json + images)."""

    def __new__(cls, dir: _Path, manifest: Optional[_Path] = None) -> Self: ...
    @property
    def frames(self) -> int: ...
    @property
    def size(self) -> Tuple[int, int]: ...
    @property
    def bit_depth(self) -> int: ...
    @property
    def frame_rate(self) -> float: ...
    @property
    def bayer(self) -> Optional[str]: ...
    @property
    def patterns(self) -> PatternSet: ...
    def calibration(self, calib: Optional[_Path] = None) -> Calibration: ...
    def read_frame(self, i: int) -> Union[npt.NDArray[np.uint8], npt.NDArray[np.uint16]]: ...

@final
class Frame:
    """One reconstructed frame (arrays organised like the camera image)."""

    @property
    def xyz(self) -> npt.NDArray[np.float32]: ...
    @property
    def texture(self) -> npt.NDArray[np.uint8]: ...
    @property
    def phase(self) -> npt.NDArray[np.float32]: ...
    @property
    def modulation(self) -> Optional[npt.NDArray[np.float32]]: ...
    @property
    def mask(self) -> npt.NDArray[np.bool_]: ...
    @property
    def valid(self) -> int: ...

@final
class Sensor:
    """The sensing pipeline for one calibration, pattern set and image size."""

    def __new__(
        cls,
        calibration: Calibration,
        patterns: PatternSet,
        *,
        size: Optional[Tuple[int, int]] = None,
        bit_depth: int = 8,
        bayer: Optional[str] = None,
        z_min: Optional[float] = None,
        min_amplitude: Optional[float] = None,
        min_modulation: Optional[float] = None,
        min_contrast: Optional[float] = None,
        min_code_contrast: Optional[float] = None,
        erode: int = 1,
        jump_fix: bool = True,
        fast: bool = True,
    ) -> Self: ...
    @staticmethod
    def for_capture(
        capture: Capture, calibration: Optional[Calibration] = None, **options: Any
    ) -> Sensor: ...
    @property
    def image_count(self) -> int: ...
    @property
    def size(self) -> Tuple[int, int]: ...
    @property
    def period(self) -> float: ...
    def process(self, images: _Images, *, out: Optional[Frame] = None) -> Frame: ...
    def encode(
        self,
        container: str = "png",
        layout: str = "paper",
        scale: Optional[float] = None,
        embed_calibration: bool = True,
    ) -> bytes: ...

@final
class SimFrame:
    """One frame of the virtual rig: captures and ground truth."""

    @property
    def images(self) -> npt.NDArray[np.uint8]: ...
    @property
    def truth_xyz(self) -> npt.NDArray[np.float32]: ...
    @property
    def truth_texture(self) -> npt.NDArray[np.uint8]: ...

def simulate(
    scene: str,
    *,
    frames: int = 1,
    noise: float = 1.0,
    seed: int = 1,
    gamma: float = 1.0,
    blur: float = 0.0,
    ambient: float = 10.0,
    bayer: Optional[str] = None,
) -> List[SimFrame]: ...
def decode_frame(data: bytes, calibration: Optional[Calibration] = None) -> Frame: ...
def decode_correspondence(
    images: _Images,
    patterns: PatternSet,
    *,
    bit_depth: int = 8,
    min_amplitude: Optional[float] = None,
    min_modulation: Optional[float] = None,
    min_contrast: Optional[float] = None,
    min_code_contrast: Optional[float] = None,
) -> npt.NDArray[np.float32]: ...
HAS_VIDEO: bool
HAS_OPENCV: bool

@final
class Video:
    """The 3D frames of an MP4 recording or an HLS playlist (needs HAS_VIDEO)."""

    def __new__(
        cls,
        path: _Path,
        *,
        calibration: Optional[Calibration] = None,
        params: Optional[_Path] = None,
    ) -> Self: ...
    @property
    def size(self) -> Tuple[int, int]: ...
    @property
    def frames(self) -> Optional[int]: ...
    @property
    def frame_rate(self) -> Optional[float]: ...
    @property
    def header(self) -> str: ...
    def __iter__(self) -> Iterator[Frame]: ...
    def __next__(self) -> Frame: ...

@final
class Live:
    """A live stream of `fringecast serve` (ws://HOST:PORT/ws/STREAM), decoded frame by frame
    (needs HAS_VIDEO)."""

    def __new__(
        cls, url: str, *, token: Optional[str] = None, timeout: Optional[float] = 10.0
    ) -> Self: ...
    @property
    def stream(self) -> str: ...
    @property
    def size(self) -> Tuple[int, int]: ...
    @property
    def fps(self) -> float: ...
    @property
    def codec(self) -> str: ...
    @property
    def init(self) -> str: ...
    @property
    def calibration(self) -> Calibration: ...
    @property
    def index(self) -> Optional[int]: ...
    @property
    def capture_time_us(self) -> Optional[int]: ...
    @property
    def dropped(self) -> int: ...
    @property
    def state(self) -> str: ...
    @property
    def reason(self) -> Optional[str]: ...
    @property
    def closed(self) -> bool: ...
    def close(self) -> None: ...
    def __enter__(self) -> Self: ...
    def __exit__(
        self,
        exc_type: Optional[Type[BaseException]],
        exc: Optional[BaseException],
        tb: Optional[TracebackType],
    ) -> bool: ...
    def __iter__(self) -> Iterator[Frame]: ...
    def __next__(self) -> Frame: ...

def read_xyz_npy(path: _Path) -> npt.NDArray[np.float32]: ...
def xyz_npy_bytes(xyz: npt.NDArray[np.float32]) -> bytes: ...
