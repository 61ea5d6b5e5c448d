"""Frames the camera sent that the detector never processed (uam_perception.frame_skips)."""

from uam_perception.frame_skips import FrameSkips

MS = 1_000_000


def test_frames_replaced_in_the_queue_are_counted_once_a_newer_one_is_processed():
    skips = FrameSkips()
    for k in range(5):
        skips.offered(20 * k * MS)
    skips.took(0)
    assert skips.skipped == 0
    skips.took(80 * MS)                 # 20, 40 and 60 ms were replaced by 80 ms
    assert (skips.skipped, skips.processed) == (3, 2)


def test_a_frame_waiting_for_its_turn_is_not_skipped():
    skips = FrameSkips()
    skips.offered(0)
    skips.offered(20 * MS)
    skips.took(0)
    assert skips.skipped == 0           # 20 ms may still come
    skips.took(20 * MS)
    assert skips.skipped == 0


def test_camera_info_after_its_image_and_late_offers():
    skips = FrameSkips()
    skips.took(0)
    skips.offered(0)                    # its camera_info came after the image
    skips.offered(0)                    # twice: still one frame
    skips.took(40 * MS)
    assert skips.skipped == 0
    skips.offered(20 * MS)              # offered after 40 ms was processed: never will be
    assert skips.skipped == 1
    skips.offered(60 * MS)
    skips.offered(60 * MS)
    skips.took(80 * MS)
    assert skips.skipped == 2


def test_without_images_the_oldest_offers_are_counted_past_the_bound():
    skips = FrameSkips(keep=4)
    for k in range(10):
        skips.offered(k * MS)
    assert skips.skipped == 6
    skips.took(9 * MS)
    assert skips.skipped == 9
