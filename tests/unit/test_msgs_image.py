"""msgs.encode writes a sensor_msgs/Image exactly as the rosbags typestore does (it joins the parts itself)."""

import numpy as np

from pipeline import msgs

IMAGE = "sensor_msgs/msg/Image"


def _images():
    rng = np.random.default_rng(7)
    for frame_id in ("", "c", "ca", "cam", "camera", "depth_optical_frame", "kamera_ä"):
        for encoding in ("", "8", "mono8", "32FC1", "16UC1", "rgb8"):
            for n in (0, 1, 3, 4, 5, 1000, 4099):
                yield msgs.make(IMAGE, header=msgs.header(int(rng.integers(0, 2**31 * 10**9)), frame_id),
                                height=int(rng.integers(0, 2**32)), width=int(rng.integers(0, 2**32)),
                                encoding=encoding, is_bigendian=int(rng.integers(0, 2)),
                                step=int(rng.integers(0, 2**32)),
                                data=rng.integers(0, 256, n, dtype=np.uint8))


def test_image_bytes_match_the_typestore():
    for m in _images():
        assert bytes(msgs.encode(m, IMAGE)) == bytes(msgs.TYPESTORE.serialize_cdr(m, IMAGE))


def test_image_from_helpers_and_views_round_trips():
    depth = np.arange(12, dtype=np.float32).reshape(3, 4)
    for m in (msgs.depth_image(depth, 5, "camera"), msgs.depth_image(depth[:, ::2], 5, "c"),
              msgs.mono8_image(np.eye(3, dtype=np.uint8), 9, "mask")):
        raw = msgs.encode(m)
        assert bytes(raw) == bytes(msgs.TYPESTORE.serialize_cdr(m, IMAGE))
        back = msgs.decode(raw, IMAGE)
        assert (back.height, back.width, back.encoding, back.header.frame_id) == (m.height, m.width, m.encoding, m.header.frame_id)
        np.testing.assert_array_equal(back.data, m.data)
    strided = msgs.make(IMAGE, height=1, width=3, encoding="mono8", step=3,
                        data=np.arange(6, dtype=np.uint8)[::2])
    assert bytes(msgs.encode(strided)) == bytes(msgs.TYPESTORE.serialize_cdr(strided, IMAGE))
