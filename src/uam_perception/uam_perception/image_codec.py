"""Decoding of raw ``sensor_msgs/Image`` fields into a grayscale array (pure numpy, no ROS).

The node shells pass the plain field values (``encoding``, ``width``, ``height``, ``step``,
``is_bigendian``, ``data``), never the message, so this module stays a pure core.

Supported encodings: ``mono8``, ``mono16``, ``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``.
``step`` (bytes per row, possibly padded) is honoured; ``mono16`` honours ``is_bigendian``
and is scaled to 8 bits by ``round(v / 257)``; colour images become luma with the ITU-R
BT.601 weights (0.299 R + 0.587 G + 0.114 B, as ``cv2.cvtColor``), rounded to uint8.
"""

from typing import Any, Dict, Tuple

import numpy as np
from numpy.typing import NDArray

# encoding -> (channels, bytes per channel, index of R, G, B or None for mono)
_LAYOUT: Dict[str, Tuple[int, int, Any]] = {
    'mono8': (1, 1, None),
    'mono16': (1, 2, None),
    'rgb8': (3, 1, (0, 1, 2)),
    'bgr8': (3, 1, (2, 1, 0)),
    'rgba8': (4, 1, (0, 1, 2)),
    'bgra8': (4, 1, (2, 1, 0)),
}
SUPPORTED_ENCODINGS = tuple(_LAYOUT)
_LUMA = np.array([0.299, 0.587, 0.114])
_MAX_SIDE = 1 << 15


class ImageCodecError(ValueError):
    """An image cannot be decoded; the message names the field and the problem."""


class UnsupportedEncodingError(ImageCodecError):
    """The ``encoding`` is not one of ``SUPPORTED_ENCODINGS``."""


class ImageSizeError(ImageCodecError):
    """``width``, ``height``, ``step`` and the size of ``data`` do not agree."""


def bytes_per_pixel(encoding: str) -> int:
    """Return the bytes per pixel of ``encoding``.

    Raises:
        UnsupportedEncodingError: for an encoding outside ``SUPPORTED_ENCODINGS``.
    """
    if encoding not in _LAYOUT:
        raise UnsupportedEncodingError(
            f'encoding = {encoding!r} is not supported; allowed: {list(SUPPORTED_ENCODINGS)}')
    channels, depth, _ = _LAYOUT[encoding]
    return channels * depth


def _as_bytes(data: Any) -> NDArray[np.uint8]:
    """Return ``data`` (bytes, bytearray, memoryview, array.array, ndarray, list) as uint8."""
    if isinstance(data, np.ndarray):
        return np.ascontiguousarray(data).reshape(-1).view(np.uint8)
    if isinstance(data, (list, tuple)):
        return np.asarray(data, dtype=np.uint8)
    try:
        return np.frombuffer(memoryview(data).cast('B'), dtype=np.uint8)
    except TypeError:
        raise ImageSizeError(f'data of type {type(data).__name__} is not a byte buffer') from None


def decode_gray(encoding: str, width: int, height: int, step: int, data: Any,
                is_bigendian: bool = False) -> NDArray[np.uint8]:
    """Return the image as a 2-D uint8 grayscale array of shape (height, width).

    Args:
        encoding: ``sensor_msgs/Image.encoding``.
        width, height: image size, px (> 0).
        step: bytes per row, >= width * bytes per pixel (rows may be padded).
        data: the pixel bytes, ``step * height`` of them.
        is_bigendian: byte order of ``mono16`` samples.

    Raises:
        UnsupportedEncodingError: for an unsupported encoding.
        ImageSizeError: for a non-positive size, a step shorter than a row, or a data
            length other than ``step * height``.
    """
    bpp = bytes_per_pixel(encoding)
    for name, value in (('width', width), ('height', height)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or \
                not 0 < int(value) <= _MAX_SIDE:
            raise ImageSizeError(f'{name} = {value!r} is outside the allowed range '
                                 f'[1, {_MAX_SIDE}]')
    width, height = int(width), int(height)
    row = width * bpp
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or int(step) < row:
        raise ImageSizeError(f'step = {step!r} is shorter than a row of {width} px x {bpp} '
                             f'bytes = {row} bytes ({encoding})')
    step = int(step)
    buf = _as_bytes(data)
    if buf.size != step * height:
        raise ImageSizeError(f'data has {buf.size} bytes; {encoding} {width}x{height} with step '
                             f'{step} needs step x height = {step * height}')
    rows = buf.reshape(height, step)[:, :row]
    channels, depth, rgb = _LAYOUT[encoding]
    if depth == 2:
        dtype = np.dtype('>u2' if is_bigendian else '<u2')
        wide = np.ascontiguousarray(rows).view(dtype).astype(np.uint32)
        return ((wide * 2 + 257) // 514).astype(np.uint8)  # round(v / 257)
    if rgb is None:
        return np.ascontiguousarray(rows)
    px = rows.reshape(height, width, channels)[..., list(rgb)].astype(np.float64)
    return np.clip(np.rint(px @ _LUMA), 0, 255).astype(np.uint8)


def encode_mono8(gray: np.ndarray) -> Tuple[str, int, int, int, bytes]:
    """Return ``(encoding, width, height, step, data)`` of a 2-D uint8 image as ``mono8``.

    Raises:
        ImageSizeError: unless ``gray`` is a non-empty 2-D uint8 array.
    """
    img = np.asarray(gray)
    if img.ndim != 2 or img.dtype != np.uint8 or img.size == 0:
        raise ImageSizeError(f'gray must be a non-empty 2-D uint8 array, got shape '
                             f'{img.shape} dtype {img.dtype}')
    h, w = img.shape
    return 'mono8', int(w), int(h), int(w), np.ascontiguousarray(img).tobytes()
