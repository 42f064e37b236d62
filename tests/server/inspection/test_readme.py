"""The zip's README says which images are left out of transforms.json / COLMAP, and why."""

from __future__ import annotations

from server.inspection import ExportImage
from server.inspection.readme import NO_INTRINSICS, readme_text
from shared import camera, se3, tagging

T0_NS = 1_767_225_600_000_000_000
K = camera.PinholeIntrinsics.from_hfov()


def test_readme_lists_the_images_left_out_with_their_reason() -> None:
    tagged = tagging.ImageTag(T0_NS, tagging.INTERPOLATED, se3.identity(), gap_s=0.02)
    images = [
        ExportImage("live.jpg", tagged, K),
        ExportImage("no_focal.jpg", tagged),
        ExportImage("late.jpg", tagging.untagged(T0_NS, "no pose within 0.5 s")),
    ]
    text = readme_text("f1", "d1", images)
    assert "Images: 3 (2 tagged, 1 with" in text
    assert f"no_focal.jpg  {NO_INTRINSICS}" in text
    assert "late.jpg  untagged: no pose within 0.5 s" in text
    assert "live.jpg" not in text


def test_readme_says_none_when_every_image_is_exported() -> None:
    tagged = tagging.ImageTag(T0_NS, tagging.INTERPOLATED, se3.identity(), gap_s=0.02)
    text = readme_text("f1", "d1", [ExportImage("a.jpg", tagged, K)])
    assert "Left out of transforms.json and colmap/: none" in text
