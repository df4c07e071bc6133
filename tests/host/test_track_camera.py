"""Ceiling-camera calibration against the synthetic pinhole camera (isas_crawler.track.synth)."""

import numpy as np
import pytest

from isas_crawler.track import synth
from isas_crawler.track.camera import (Board, CalibrationError, CameraModel, calibrate_intrinsics, load_camera,
                                       save_camera, table_plane)

BOARD = Board(synth.INTRINSIC_BOARD.cols, synth.INTRINSIC_BOARD.rows, synth.INTRINSIC_BOARD.square)
TABLE = Board(synth.TABLE_BOARD.cols, synth.TABLE_BOARD.rows, synth.TABLE_BOARD.square)


@pytest.fixture(scope="module")
def calibrated():
    cam, views, table_img = synth.calibration_images()
    model, used = calibrate_intrinsics(views, BOARD)
    return cam, table_plane(model, table_img, TABLE), used


def test_intrinsics_recover_the_rendered_camera(calibrated):
    cam, model, used = calibrated
    assert sum(ok for _n, ok in used) >= 9
    K, d = model.matrix, model.dist
    assert K[0, 0] == pytest.approx(cam.fx, rel=0.02) and K[1, 1] == pytest.approx(cam.fy, rel=0.02)
    assert abs(K[0, 2] - cam.cx) < 0.01 * cam.width and abs(K[1, 2] - cam.cy) < 0.01 * cam.height
    assert d[0] == pytest.approx(cam.k1, rel=0.05)
    assert model.rms_px < 0.5 and model.table_rms_px < 0.5
    # the radial displacement at the image corner within a few percent of the true one
    corner = np.array([[-cam.cx / cam.fx, -cam.cy / cam.fy]])
    true_shift = np.linalg.norm(cam.distort(corner) - corner) * cam.fx
    r2 = np.sum(corner ** 2)
    fit_shift = np.linalg.norm(corner * (d[0] * r2 + d[1] * r2 ** 2 + d[4] * r2 ** 3)) * K[0, 0]
    assert fit_shift == pytest.approx(true_shift, rel=0.03)


def test_table_plane_and_led_plane(calibrated):
    cam, model, _ = calibrated
    assert model.camera_height == pytest.approx(cam.centre[2], rel=0.01)
    assert model.led_height == 0.095
    # a point on the LED plane: pixel → plane → pixel is the identity; the plane frame is right-handed z-up
    ex, ey, up = model.plane_axes()
    assert np.cross(ex, ey) @ up == pytest.approx(1.0)
    px = np.array([[100.0, 80.0], [320.0, 240.0], [600.0, 450.0]])
    xy = model.pixel_to_plane(px)
    assert np.allclose(model.plane_to_pixel(xy), px, atol=1e-6)
    # distances on the LED plane are true distances: two LED-height points 0.5 m apart in the world
    a, b = np.array([0.4, 0.3, 0.095]), np.array([0.9, 0.3, 0.095])
    pa, pb = model.pixel_to_plane(cam.project(np.stack([a, b])))
    assert np.linalg.norm(pa - pb) == pytest.approx(0.5, abs=0.002)
    # the same pixels on the table plane itself give points further apart (they are lower, in the cone)
    ta, tb = model.pixel_to_plane(cam.project(np.stack([a, b])), height=0.0)
    assert np.linalg.norm(ta - tb) > 0.52


def test_camera_file_round_trip(calibrated, tmp_path):
    _, model, _ = calibrated
    path = save_camera(model, tmp_path / "cam.json")
    back = load_camera(path)
    assert np.allclose(back.matrix, model.matrix) and np.allclose(back.dist, model.dist)
    assert np.allclose(back.table_R, model.table_R) and back.led_height == model.led_height
    px = [[200.0, 300.0]]
    assert np.allclose(back.pixel_to_plane(px), model.pixel_to_plane(px))
    (tmp_path / "bad.json").write_text('{"image_size": [640, 480]}')
    with pytest.raises(CalibrationError, match="not a camera calibration"):
        load_camera(tmp_path / "bad.json")


def test_too_few_views_and_no_board():
    cam, views, _ = synth.calibration_images()
    with pytest.raises(CalibrationError, match="at least 4 views"):
        calibrate_intrinsics(views[:2], BOARD)
    blank = np.full((cam.height, cam.width, 3), 200, np.uint8)
    model = CameraModel((cam.width, cam.height), np.eye(3), np.zeros(5))
    with pytest.raises(CalibrationError, match="not found"):
        table_plane(model, blank, TABLE)
    with pytest.raises(CalibrationError, match="COLSxROWS"):
        Board.parse("nine", 0.02)
    with pytest.raises(CalibrationError, match="cols != rows"):
        Board.parse("6x6", 0.02)
    assert Board.parse("9x6", 0.02).object_points()[10, 0] == pytest.approx(0.02)
