"""Tests of the pure sensor_msgs/Image decoder ``uam_perception.image_codec``."""

import array

import cv2
import numpy as np
import pytest

from uam_perception.image_codec import (bytes_per_pixel, decode_gray, encode_mono8,
                                        ImageCodecError, ImageSizeError, SUPPORTED_ENCODINGS,
                                        UnsupportedEncodingError)

RNG_SEED = 0


def _padded(rows: np.ndarray, pad: int) -> bytes:
    """Return the (H, row_bytes) uint8 array with ``pad`` junk bytes appended to every row."""
    junk = np.full((rows.shape[0], pad), 0xAB, dtype=np.uint8)
    return np.hstack([rows, junk]).tobytes()


@pytest.mark.parametrize('pad', [0, 3])
def test_mono8_round_trip_with_row_padding(pad):
    rng = np.random.default_rng(RNG_SEED)
    img = rng.integers(0, 256, size=(7, 11), dtype=np.uint8)
    out = decode_gray('mono8', 11, 7, 11 + pad, _padded(img, pad))
    np.testing.assert_array_equal(out, img)
    assert out.dtype == np.uint8 and out.shape == (7, 11)


@pytest.mark.parametrize('big', [False, True])
def test_mono16_honours_endianness_and_scales(big):
    rng = np.random.default_rng(RNG_SEED)
    img16 = rng.integers(0, 65536, size=(5, 6), dtype=np.uint16)
    img16[0, 0], img16[0, 1] = 0, 65535
    raw = img16.astype('>u2' if big else '<u2').view(np.uint8).reshape(5, 12)
    out = decode_gray('mono16', 6, 5, 12 + 2, _padded(raw, 2), is_bigendian=big)
    np.testing.assert_array_equal(out, np.rint(img16 / 257.0).astype(np.uint8))
    assert out[0, 0] == 0 and out[0, 1] == 255


def test_mono16_wrong_endianness_gives_other_values():
    img16 = np.array([[0x0100, 0xFF00]], dtype=np.uint16)
    raw = img16.astype('<u2').view(np.uint8).tobytes()
    assert decode_gray('mono16', 2, 1, 4, raw).tolist() == [[1, 254]]
    assert decode_gray('mono16', 2, 1, 4, raw, is_bigendian=True).tolist() == [[0, 1]]


@pytest.mark.parametrize('encoding,code', [
    ('rgb8', cv2.COLOR_RGB2GRAY), ('bgr8', cv2.COLOR_BGR2GRAY),
    ('rgba8', cv2.COLOR_RGBA2GRAY), ('bgra8', cv2.COLOR_BGRA2GRAY)])
def test_colour_matches_opencv_luma(encoding, code):
    rng = np.random.default_rng(RNG_SEED)
    ch = bytes_per_pixel(encoding)
    img = rng.integers(0, 256, size=(9, 13, ch), dtype=np.uint8)
    out = decode_gray(encoding, 13, 9, 13 * ch + 5, _padded(img.reshape(9, -1), 5))
    ref = cv2.cvtColor(img, code)
    assert np.max(np.abs(out.astype(int) - ref.astype(int))) <= 1


def test_pure_red_and_blue_are_told_apart():
    red_rgb = bytes([255, 0, 0])
    assert decode_gray('rgb8', 1, 1, 3, red_rgb)[0, 0] == 76      # 0.299 * 255
    assert decode_gray('bgr8', 1, 1, 3, red_rgb)[0, 0] == 29      # read as blue


def test_accepts_array_and_ndarray_buffers():
    img = np.arange(12, dtype=np.uint8).reshape(3, 4)
    for data in (array.array('B', img.tobytes()), img, bytearray(img.tobytes()),
                 memoryview(img.tobytes()), img.reshape(-1).tolist()):
        np.testing.assert_array_equal(decode_gray('mono8', 4, 3, 4, data), img)


@pytest.mark.parametrize('encoding', ['yuv422', '8UC1', '', 'MONO8', 'bayer_rggb8'])
def test_unsupported_encoding_is_named(encoding):
    with pytest.raises(UnsupportedEncodingError, match='encoding'):
        decode_gray(encoding, 2, 2, 2, bytes(4))


@pytest.mark.parametrize('width,height,step,size,field', [
    (4, 3, 4, 11, 'data'),          # one byte short
    (4, 3, 4, 13, 'data'),          # one byte too many
    (4, 3, 3, 9, 'step'),           # step shorter than a row
    (0, 3, 0, 0, 'width'),
    (4, -1, 4, 0, 'height'),
    (4, 3, 5, 12, 'data'),          # padding declared but not present
])
def test_size_mismatch_is_named(width, height, step, size, field):
    with pytest.raises(ImageSizeError, match=field):
        decode_gray('mono8', width, height, step, bytes(size))


def test_rgb_size_counts_channels():
    with pytest.raises(ImageSizeError, match='needs step x height = 36'):
        decode_gray('rgb8', 4, 3, 12, bytes(12))


def test_errors_are_value_errors():
    assert issubclass(ImageCodecError, ValueError)
    assert set(SUPPORTED_ENCODINGS) == {'mono8', 'mono16', 'rgb8', 'bgr8', 'rgba8', 'bgra8'}


def test_encode_mono8_round_trip():
    rng = np.random.default_rng(RNG_SEED)
    img = rng.integers(0, 256, size=(4, 5), dtype=np.uint8)
    enc, w, h, step, data = encode_mono8(img)
    assert (enc, w, h, step) == ('mono8', 5, 4, 5)
    np.testing.assert_array_equal(decode_gray(enc, w, h, step, data), img)
    with pytest.raises(ImageSizeError, match='2-D uint8'):
        encode_mono8(np.zeros((2, 2, 3), dtype=np.uint8))
