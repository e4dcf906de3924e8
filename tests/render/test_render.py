"""Renderer contracts: pixels where the body is, layouts, MP4/GIF frame counts and timing, back-end errors,
CLI."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

if importlib.util.find_spec("pyrender") is None:  # not importorskip: importing it would load OpenGL too early
    pytest.skip("needs the render extra (pyrender)", allow_module_level=True)

from pgr2m.cli import main  # noqa: E402
from pgr2m.motion import Motion  # noqa: E402
from pgr2m.render import (  # noqa: E402
    RenderConfig,
    StageConfig,
    Track,
    expand_parts,
    parse_span,
    render_still,
    render_to_file,
)
from pgr2m.render.camera import project  # noqa: E402
from pgr2m.render.compose import _build  # noqa: E402

RED = (1.0, 0.0, 0.0)
GREEN = (0.0, 0.9, 0.0)
SMALL = RenderConfig(width=160, height=120, captions=False, timeline=False, stage=StageConfig(shadows=False))


def _mask(img: np.ndarray, channel: int) -> np.ndarray:
    """Pixels where ``channel`` clearly dominates (a saturated figure colour; floor and sky are grey)."""
    c = img.astype(int)
    others = [k for k in range(3) if k != channel]
    return (c[..., channel] > 90) & (c[..., channel] - c[..., others].max(-1) > 50)


def _short(motion: Motion, frames: int) -> Motion:
    return motion.frames(0, frames)


def test_body_pixels_lie_where_the_joints_project(wave_motion):
    tracks = [Track(wave_motion, color=RED)]
    img = render_still(tracks, SMALL)
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    body = _mask(img, 0)
    assert body.mean() > 0.02, "the figure covers almost no pixels"
    grey = (np.abs(img.astype(int) - img.mean(-1, keepdims=True)).max(-1) < 12) & (img.mean(-1) < 235)
    assert grey.mean() > 0.2, "no floor visible"
    # the joints, projected with the same camera, fall on red pixels
    sc = _build(tracks, SMALL)
    try:
        t = sc.n // 2
        uv = project(sc.placed[0][t], sc.poses[t], sc.camera.yfov_deg, 160, 120)
    finally:
        sc.stage.close()
    inside = np.isfinite(uv).all(1) & (uv[:, 0] >= 0) & (uv[:, 0] < 160) & (uv[:, 1] >= 0) & (uv[:, 1] < 120)
    assert inside.all(), "the camera does not frame every joint"
    hits = [body[max(int(v) - 1, 0) : int(v) + 2, max(int(u) - 1, 0) : int(u) + 2].any() for u, v in uv]
    assert np.mean(hits) > 0.8


def test_highlight_tints_only_the_named_part(wave_motion):
    hl = expand_parts(["right_arm"], wave_motion.joint_names)
    assert "right_wrist" in hl and "left_wrist" not in hl
    img = render_still(
        [Track(wave_motion, color=(0.2, 0.2, 0.9), highlight=hl)], replace(SMALL, stage=replace(SMALL.stage))
    )
    tinted = _mask(img, 0)
    blue = _mask(img, 2)
    assert tinted.sum() > 15 and blue.sum() > 4 * tinted.sum()


def test_grid_places_figures_side_by_side_and_overlay_in_one_place(walk_motion, wave_motion):
    tracks = [Track(wave_motion, "a", color=RED), Track(wave_motion, "b", color=GREEN)]
    grid = render_still(tracks, SMALL)
    xs_r = np.nonzero(_mask(grid, 0))[1]
    xs_g = np.nonzero(_mask(grid, 1))[1]
    assert xs_r.size > 20 and xs_g.size > 20
    assert xs_r.mean() + 15 < xs_g.mean(), "grid: the first motion should stand left of the second"
    over = render_still(tracks, replace(SMALL, layout="overlay", ghost_alpha=0.5))
    xr, xg = np.nonzero(_mask(over, 0))[1], np.nonzero(_mask(over, 1))[1]
    assert xg.size > 20 and xr.size > 0
    assert abs(np.median(xg) - np.median(np.nonzero(_mask(grid, 0) | _mask(grid, 1))[1])) < 30


def test_filmstrip_rows_and_poses(walk_motion, wave_motion):
    cfg = replace(SMALL, layout="filmstrip", filmstrip_poses=4, width=240, height=100)
    img = render_still([Track(walk_motion, "walk", color=RED), Track(wave_motion, "wave", color=GREEN)], cfg)
    assert img.shape == (200, 240, 3)
    top, bottom = img[:100], img[100:]
    assert _mask(top, 0).sum() > 30 and _mask(top, 1).sum() == 0
    assert _mask(bottom, 1).sum() > 30
    # four separate figures: runs of red columns
    cols = _mask(top, 0).any(0).astype(int)
    runs = int(((np.diff(cols) == 1).sum()) + cols[0])
    assert runs == 4


def test_a_filmstrip_keeps_its_caption_lines_clear_of_the_figures(walk_motion):
    # fig6's three caption lines covered the heads of its "before" row: the row's camera now keeps them free
    cfg = replace(SMALL, layout="filmstrip", filmstrip_poses=4, width=320, height=180, captions=True)
    lines = ["a person walks forward", "edit, frames 5:15: raise the left arm", "before (the source)"]
    img = render_still([Track(walk_motion, color=RED)], cfg, caption=lines[:2])
    img2 = render_still([Track(walk_motion, "before (the source)", color=RED)], cfg, caption=lines[:2])
    px = max(int(180 * 0.045), 9)
    panel = int(np.ceil((1.35 * 3 + 0.5) * px))        # three lines of text and the panel's margin
    for im in (img, img2):
        rows = np.flatnonzero(_mask(im, 0).any(1))
        assert rows.size and rows.min() > panel * 0.9, (rows.min(), panel)


def test_mp4_frame_count_duration_and_determinism(tmp_path, wave_motion):
    import imageio.v3 as iio

    m = _short(wave_motion, 12)
    out = tmp_path / "w.mp4"
    res = render_to_file([Track(m, "wave")], out, replace(SMALL, captions=True, timeline=True), span=(3, 8))
    assert res.frames == 12 and res.fps == 20.0
    frames = iio.imread(out, plugin="pyav") if _has_pyav() else np.stack(list(iio.imiter(out)))
    assert frames.shape[0] == 12 and frames.shape[1:3] == (120, 160)
    meta = iio.immeta(out, plugin="FFMPEG") if not _has_pyav() else iio.immeta(out)
    assert float(meta["fps"]) == pytest.approx(20.0)
    assert float(meta["duration"]) == pytest.approx(0.6, abs=0.06)
    again = tmp_path / "w2.mp4"
    render_to_file([Track(m, "wave")], again, replace(SMALL, captions=True, timeline=True), span=(3, 8))
    assert out.read_bytes() == again.read_bytes()


def _has_pyav() -> bool:
    try:
        import av  # noqa: F401
    except ImportError:
        return False
    return True


def test_gif_keeps_every_frame_with_exact_delays(tmp_path, squat_still):
    from PIL import Image, ImageSequence

    out = tmp_path / "s.gif"
    res = render_to_file([Track(squat_still)], out, replace(SMALL, fps=20.0))
    assert res.frames == 10
    with Image.open(out) as im:
        durations = [f.info.get("duration") for f in ImageSequence.Iterator(im)]
    assert len(durations) == 10, "identical frames must not be merged"
    assert all(d == 50 for d in durations)
    again = tmp_path / "s2.gif"
    render_to_file([Track(squat_still)], again, replace(SMALL, fps=20.0))
    assert out.read_bytes() == again.read_bytes(), "the same motion must give the same GIF"


def test_gif_rejects_rates_it_cannot_time_and_leaves_no_file(tmp_path, wave_motion):
    from pgr2m.errors import InputError

    out = tmp_path / "x.gif"
    with pytest.raises(InputError, match="centiseconds"):
        render_to_file([Track(_short(wave_motion, 4))], out, replace(SMALL, fps=30.0))
    assert list(tmp_path.iterdir()) == []


def test_output_rate_resamples_the_clip(tmp_path, wave_motion):
    res = render_to_file([Track(_short(wave_motion, 10))], tmp_path / "r.gif", replace(SMALL, fps=10.0))
    assert res.frames == 5 and res.seconds == pytest.approx(0.5)


def test_bad_requests_are_input_errors(tmp_path, wave_motion):
    from pgr2m.errors import InputError

    with pytest.raises(InputError, match="layout"):
        render_still([Track(wave_motion)], replace(SMALL, layout="mosaic"))
    with pytest.raises(InputError, match="even"):
        render_to_file([Track(wave_motion)], tmp_path / "o.mp4", replace(SMALL, width=161))
    with pytest.raises(InputError, match="png"):
        render_to_file([Track(wave_motion)], tmp_path / "o.mp4", replace(SMALL, layout="filmstrip"))
    with pytest.raises(InputError, match="a:b"):
        parse_span("3-4")
    with pytest.raises(InputError, match="body part"):
        expand_parts(["tail"], wave_motion.joint_names)
    with pytest.raises(InputError, match="nothing to render"):
        render_still([], SMALL)


def test_no_backend_error_names_the_debian_packages():
    code = (
        "import pgr2m.render.backend as b\n"
        "b._library_loads = lambda name: False\n"
        "try:\n    b.select_backend()\nexcept b.BackendError as e:\n    print(e)\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("PYOPENGL_PLATFORM", "PGR2M_RENDER_BACKEND")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert "libegl1" in out.stdout and "libosmesa6" in out.stdout and "apt-get install" in out.stdout


def test_osmesa_backend_renders_the_same_scene():
    code = (
        "import numpy as np\nfrom pgr2m.data.procedural import wave\n"
        "from pgr2m.render import RenderConfig, StageConfig, Track, render_still, current_backend\n"
        "img = render_still([Track(wave(seconds=0.5))], RenderConfig(64, 48, captions=False, timeline=False,"
        " stage=StageConfig(shadows=False)))\n"
        "print(current_backend().name, int((img.astype(int)[..., 2] - img[..., 0] > 40).sum()))\n"
    )
    env = {**os.environ, "PGR2M_RENDER_BACKEND": "osmesa"}
    env.pop("PYOPENGL_PLATFORM", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-800:]
    name, blue = out.stdout.split()
    assert name == "osmesa" and int(blue) > 20


def test_cli_render_png_and_errors(tmp_path, capsys):
    out = tmp_path / "cli.png"
    rc = main(
        [
            "render",
            "procedural:wave",
            "procedural:squat",
            "--size",
            "160x120",
            "--highlight",
            "arms",
            "--out",
            str(out),
        ]
    )
    assert rc == 0 and out.stat().st_size > 1000
    assert "wrote" in capsys.readouterr().out
    assert main(["render", "procedural:jump", "--out", str(tmp_path / "x.png")]) == 2
    assert main(["render", "procedural:wave", "--size", "big", "--out", str(tmp_path / "x.png")]) == 2
    assert main(["render", "procedural:wave", "--labels", "a", "b", "--out", str(tmp_path / "x.png")]) == 2
    assert "--labels" in capsys.readouterr().err
    # a frame past the end was drawn as the last one without a word
    assert main(["render", "procedural:wave", "--frame", "100000", "--size", "160x120",
                 "--out", str(tmp_path / "x.png")]) == 2
    assert "frame 100000 is not a frame of the output's" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


@pytest.fixture(scope="module")
def squat_still():
    """A motion whose 10 frames are all the same pose."""
    from pgr2m.data.procedural import squat

    m = squat(seconds=1.0)
    pos = np.repeat(m.positions[:1], 10, axis=0)
    return Motion(m.joint_names, m.parents, pos, m.fps)


@pytest.mark.parametrize("mode", ["fixed", "follow", "orbit"])
def test_every_camera_mode_keeps_every_joint_in_frame(mode):
    from pgr2m.data.procedural import walk
    from pgr2m.render import CameraConfig
    from pgr2m.render.camera import camera_path

    pts = walk(seconds=4.0, turn_deg=120.0).positions.astype(np.float64)  # (T, J, 3), travels ~4 m
    cfg = CameraConfig(mode=mode, top_reserve=0.15, bottom_reserve=0.07)
    poses = camera_path(pts, 320, 240, cfg)
    assert poses.shape == (pts.shape[0], 4, 4)
    for t in range(0, pts.shape[0], 7):
        uv = project(pts[t], poses[t], cfg.yfov_deg, 320, 240)
        assert np.isfinite(uv).all()
        assert (uv[:, 0] >= 0).all() and (uv[:, 0] < 320).all()
        assert (uv[:, 1] >= 0.15 * 240 - 1).all() and (uv[:, 1] < 0.93 * 240 + 1).all(), (
            "overlaps the reserves"
        )
    if mode == "orbit":
        eye = poses[:, :3, 3]
        assert np.ptp(eye[:, 0]) > 1.0 and np.ptp(eye[:, 2]) > 1.0  # it goes round
    if mode == "fixed":
        assert np.allclose(poses, poses[:1])


def test_unknown_backend_name_is_refused():
    from pgr2m.render import BackendError, select_backend

    with pytest.raises(BackendError, match="expected auto, egl or osmesa"):
        select_backend("vulkan")


def test_long_captions_wrap_to_the_frame_and_keep_every_word():
    from pgr2m.render.overlay import caption_px, font, wrap_lines

    text = "frames 20:60 (pose-code frames 5:15): 40 pose codes and 30 residual codes changed inside the span"
    lines = wrap_lines([text, "short"], 320, 240)
    assert len(lines) > 2 and lines[-1] == "short"
    assert " ".join(lines[:-1]) == text
    f = font(caption_px(240))
    assert all(f.getlength(line) <= 320 * 0.94 for line in lines)


def test_an_overlays_ghost_stands_out_from_the_floor_and_from_the_figure_in_front(wave_motion):
    """Before/after as an overlay: the ghost (no colour given) was a pale blue at 38 % that nearly vanished on the
    light floor. It must differ clearly from what it covers and have a hue of its own."""
    beside = replace(wave_motion, positions=wave_motion.positions + np.array([0.9, 0.0, 0.0], dtype=np.float32))
    cfg = replace(SMALL, layout="overlay", width=240, height=160)
    both = render_still([Track(beside, "before"), Track(wave_motion, "after")], cfg).astype(float)
    alone = render_still([Track(beside, "before", color=(1, 1, 1)), Track(wave_motion, "after")],
                         replace(cfg, ghost_alpha=0.0)).astype(float)     # the same framing, the ghost unseen
    diff = np.abs(both - alone).sum(-1)
    ghost = diff > 6
    assert ghost.sum() > 40
    assert diff[ghost].mean() > 150, diff[ghost].mean()                   # a clear step from the floor behind it
    after = (np.abs(alone - both).sum(-1) < 1) & (alone.std(-1) > 25)      # the figure in front: saturated
    hue = lambda px: px / np.maximum(px.sum(-1, keepdims=True), 1)  # noqa: E731
    assert np.abs(hue(both[ghost]).mean(0) - hue(alone[after]).mean(0)).sum() > 0.1


def test_the_figure_casts_its_shadow_on_the_floor_where_the_key_light_puts_it(wave_motion):
    from pgr2m.render.scene import KEY_LIGHT_DIRECTION

    cfg = replace(SMALL, width=320, height=240)
    tracks = [Track(wave_motion, color=RED)]
    lit = render_still(tracks, replace(cfg, stage=StageConfig(shadows=True))).astype(int)
    unlit = render_still(tracks, cfg).astype(int)
    assert np.array_equal(unlit, render_still(tracks, cfg).astype(int)), "renders differ run to run"
    darker = (unlit - lit).min(-1) > 12  # all three channels darker: the floor in shadow
    assert darker.sum() > 150, "no shadow on the floor"
    assert ((lit - unlit).max(-1) <= 2).all(), "a shadow must only darken"
    body = _mask(unlit, 0)
    inner = body[1:-1, 1:-1] & body[:-2, 1:-1] & body[2:, 1:-1] & body[1:-1, :-2] & body[1:-1, 2:]
    assert not (darker[1:-1, 1:-1] & inner).any(), "the figure itself was darkened (beyond its edge pixels)"
    # the darkened pixels lie around the joints' projections onto the floor along the key light
    sc = _build(tracks, cfg)
    try:
        t = sc.n // 2
        x = sc.placed[0][t]
        d = KEY_LIGHT_DIRECTION / np.linalg.norm(KEY_LIGHT_DIRECTION)
        on_floor = x - (x[:, 1:2] / d[1]) * d
        uv = project(on_floor, sc.poses[t], sc.camera.yfov_deg, 320, 240)
    finally:
        sc.stage.close()
    ys, xs = np.nonzero(darker)
    (u0, v0), (u1, v1) = uv.min(0) - 12, uv.max(0) + 12
    inside = (xs >= u0) & (xs <= u1) & (ys >= v0) & (ys <= v1)
    assert inside.mean() > 0.97, "shadow pixels away from where the light projects the figure"
    # dark in proportion: the key light's share removed, a tile's shade stays a tile's shade (not black)
    ratio = lit[darker].mean() / unlit[darker].mean()
    assert 0.45 < ratio < 0.85, ratio


def test_shadow_mask_is_the_silhouette_along_the_light():
    from pgr2m.render.shadow import Casters, LightFrame, shadow_mask, shadow_window

    frame = LightFrame.of(np.array([-0.45, -1.0, -0.55]))
    uv = np.array([[0.3, -1.2], [2.0, 0.5]])
    assert np.allclose(frame.project(frame.floor_point(uv)), uv)
    assert np.allclose(frame.floor_point(uv)[:, 1], 0.0)
    ball = Casters(np.array([[0.0, 1.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]), np.array([0.1]))
    stick = Casters(np.array([[0.0, 0.5, 0.0]]), np.array([[0.0, 1.5, 0.0]]), np.array([0.05]))
    win = shadow_window(frame, [ball, stick], softness=0.02, texel=0.005)
    disc = shadow_mask(frame, ball, win, 0, softness=0.02)
    area = disc.sum() * win.texel**2
    assert abs(area - np.pi * 0.1**2) < 0.02 * np.pi * 0.1**2, area
    rows, cols = np.nonzero(disc > 0.5)
    centre = win.origin[0] + (np.array([cols.mean(), rows.mean()]) + 0.5) * win.texel
    assert np.allclose(centre, frame.project(ball.a[0]), atol=win.texel)
    bar = shadow_mask(frame, stick, win, 1, softness=0.02)  # a stadium: 2r wide, 1 m · |d × y| + 2r long
    along = np.linalg.norm(np.cross(frame.d, [0.0, 1.0, 0.0]))
    expect = 2 * 0.05 * along * 1.0 + np.pi * 0.05**2
    assert abs(bar.sum() * win.texel**2 - expect) < 0.03 * expect
    assert disc.max() == 1.0 and disc.min() == 0.0 and (disc[0] == 0).all() and (disc[:, -1] == 0).all()


def test_worker_processes_render_the_same_frames(wave_motion):
    from pgr2m.render import render_frames

    tracks = [Track(_short(wave_motion, 12), "wave", color=RED)]
    cfg = replace(SMALL, stage=StageConfig(shadows=True), captions=True, timeline=True)
    one = list(render_frames(tracks, replace(cfg, workers=1)))
    two = list(render_frames(tracks, replace(cfg, workers=2)))
    assert len(one) == len(two) == 12
    assert all(np.array_equal(a, b) for a, b in zip(one, two, strict=True))
    assert not np.array_equal(one[0], one[-1]), "the figure does not move"


def test_a_still_camera_draws_the_floor_once_and_the_frames_as_two_passes_draw_them(wave_motion):
    """A camera that does not move: the floor is rendered once and each frame redraws only the box of the figure
    and its shadow over it. Frames must match the full two-pass render (away from a rare floor-triangle seam
    pixel) and keep the shadow whole, not cut at the box."""
    tracks = [Track(_short(wave_motion, 6), color=RED)]
    cfg = replace(SMALL, width=320, height=240, stage=StageConfig(shadows=True))
    sc = _build(tracks, cfg)
    try:
        assert sc.stage._still_camera is not None, "a fixed camera is a still camera"
        for t in (0, 5):
            still = sc.stage.render(t, sc.poses[t]).astype(int)
            assert sc.stage._background is not None
            sc.stage._still_camera, keep = None, sc.stage._still_camera
            full = sc.stage.render(t, sc.poses[t]).astype(int)
            sc.stage._still_camera = keep
            diff = np.abs(still - full).max(-1)
            assert (diff > 3).mean() < 2e-3, (diff > 3).sum()
            assert _mask(still, 0).sum() == _mask(full, 0).sum() > 100
    finally:
        sc.stage.close()
    moving = _build(tracks, replace(cfg, camera=replace(cfg.camera, mode="orbit")))
    try:
        assert moving.stage._still_camera is None
    finally:
        moving.stage.close()


def test_the_figures_lean_shading_matches_pyrenders_shader(wave_motion):
    """The figures are shaded by the stage's own program (render/shading.py); pyrender's mesh shader, with the
    same material and lights, must give the same pixels but where surfaces meet (depth ties)."""
    tracks = [Track(_short(wave_motion, 3), color=(0.85, 0.25, 0.20))]
    sc = _build(tracks, replace(SMALL, width=320, height=240))
    try:
        lean = sc.stage.render(1, sc.poses[1]).astype(int)
        r = sc.stage._renderer._renderer
        del r._get_primitive_program  # pyrender's choice of program again …
        sc.stage.floor.attach(r)  # … but for the floor's
        theirs = sc.stage.render(1, sc.poses[1]).astype(int)
    finally:
        sc.stage.close()
    body = _mask(lean, 0) & _mask(theirs, 0)
    assert body.sum() > 300
    diff = np.abs(lean - theirs).max(-1)[body]
    assert diff.mean() < 0.1 and np.percentile(diff, 99) <= 1, (diff.mean(), np.percentile(diff, 99))


def test_a_mocap_root_left_at_the_origin_is_not_drawn(tmp_path):
    """A Bandai Namco-style take whose root joint stays at the origin while the hips walk away: the link between
    them is no bone (it was drawn as a stick across the floor, and the camera kept the origin in view); a ground
    root that follows under the hips is kept."""
    from bvh_fixtures import bandai_namco_bvh

    from pgr2m.data.motion_io import load_motion
    from pgr2m.data.procedural import walk
    from pgr2m.render.compose import Track, _drawable

    joints = walk(seconds=2.0).positions.astype(np.float64)
    for root, dropped in (("origin", True), ("floor", False)):
        path = tmp_path / f"{root}.bvh"
        path.write_text(bandai_namco_bvh(joints, fps=20.0, root=root))
        m = load_motion(path)
        got = _drawable(Track(m)).motion
        assert (got.num_joints == m.num_joints - 1) is dropped, root
        if dropped:
            assert got.joint_names[0] == "Hips" and got.parents[0] == -1
            np.testing.assert_array_equal(got.positions, m.positions[:, 1:])
    out = tmp_path / "take.png"
    assert main(["render", str(tmp_path / "origin.bvh"), "--out", str(out), "--size", "160x120"]) == 0
    import imageio.v3 as iio

    assert iio.imread(out).std() > 5                                                  # pixels were drawn


def test_a_caption_or_label_with_a_newline_renders(tmp_path):
    """A prompt or label with a newline (or tab) made the text layout fail: a newline starts a caption line, and
    a label is one line."""
    from pgr2m.data.procedural import walk

    m = walk(seconds=0.5).with_metadata(text="a person walks\nforward")
    path = tmp_path / "w.npz"
    m.save(path)
    out = tmp_path / "w.png"
    assert main(["render", str(path), "--out", str(out), "--labels", "x\ny\tz", "--size", "160x120"]) == 0
    assert out.is_file()


def test_a_bad_render_workers_setting_is_one_clear_error(monkeypatch):
    """PGR2M_RENDER_WORKERS 'abc' or -5 was ignored and 100000 started 60 renderers on 2 cores (an audit)."""
    from pgr2m.errors import InputError
    from pgr2m.render.compose import RenderConfig
    from pgr2m.render.workers import movie_workers

    for bad in ("abc", "-5", "0"):
        monkeypatch.setenv("PGR2M_RENDER_WORKERS", bad)
        with pytest.raises(InputError, match="PGR2M_RENDER_WORKERS"):
            movie_workers(RenderConfig(), 1000)
    monkeypatch.setenv("PGR2M_RENDER_WORKERS", "100000")
    assert movie_workers(RenderConfig(), 1000) <= 4 * os.cpu_count()


def test_a_long_walk_followed_by_the_camera_is_lit_alike_at_its_start_and_end():
    """The fill light at the camera was set for the whole motion's centre: following a 30 s walk 40 m along, the
    figure and the floor around it came out white by its end. It is set for the figures of each frame now."""
    from pgr2m.data.procedural import walk
    from pgr2m.render import CameraConfig

    m = walk(seconds=30.0)
    assert np.ptp(m.positions[:, 0, 2]) > 20.0                          # a long way
    cfg = replace(SMALL, camera=CameraConfig(mode="follow"))
    sc = _build([Track(m, color=RED)], cfg)
    try:
        first, last = (sc.stage.render(t, sc.poses[t]).astype(int) for t in (5, sc.n - 5))
    finally:
        sc.stage.close()
    white = [float((img.min(-1) > 245).mean()) for img in (first, last)]
    assert white[1] <= white[0] + 0.05, white
    assert abs(float(last.mean()) - float(first.mean())) < 12, (first.mean(), last.mean())
    body = [_mask(img, 0).mean() for img in (first, last)]                # the figure keeps its colour
    assert body[1] > 0.5 * body[0] > 0, body


def test_a_shot_is_captioned_by_the_segment_of_each_frame_and_its_bar_ticked_where_segments_begin(walk_motion):
    # a long shot's video showed the whole timeline as one caption and no segment on its bar (an audit)
    from pgr2m.render.compose import _segments
    from pgr2m.render.overlay import OverlaySpec, draw_overlay

    shot = walk_motion.with_metadata(timeline=[{"start_s": 0.0, "end_s": 1.0, "text": "a person walks forward"},
                                               {"start_s": 1.0, "end_s": 2.0, "text": "a person bows"}])
    segs = _segments(shot, 20.0)
    assert segs == ((0, 20, "a person walks forward"), (20, 40, "a person bows"))
    blank = np.full((240, 320, 3), 128, np.uint8)
    plain = OverlaySpec(num_frames=40, frame=30, fps=20.0, show_time=False)
    a = draw_overlay(blank, replace(plain, segments=segs))
    b = draw_overlay(blank, plain)
    h, w = blank.shape[:2]
    margin = max(h // 60, 3)
    x = margin * 2 + 20 * (w - 4 * margin) / 39                 # frame 20 on the bar
    bar = slice(h - margin * 2 - max(h // 40, 3) - 2, h - margin * 2 + 2)
    cols = slice(int(x) - 1, int(x) + 2)
    assert a[bar, cols].mean() > b[bar, cols].mean() + 40           # a white tick where "bows" begins
    assert (a[: h // 4] != b[: h // 4]).any()                         # the frame's segment captioned at the top
    assert not (b[: h // 4] != blank[: h // 4]).any()


def test_a_body_part_is_found_on_a_take_of_a_known_rig(tmp_path, capsys):
    # `render take.bvh --highlight right_leg` was refused: the part names are T2M's (an audit)
    from bvh_fixtures import bandai_namco_bvh

    from pgr2m.data.procedural import PROCEDURAL_CLIPS
    from pgr2m.data.retarget import part_aliases
    from pgr2m.render.figure import expand_parts

    path = tmp_path / "take.bvh"
    path.write_text(bandai_namco_bvh(PROCEDURAL_CLIPS["wave"]().positions, fps=20))
    from pgr2m.data.motion_io import load_motion

    names = load_motion(path).joint_names
    aliases = part_aliases(names)
    assert expand_parts(["right_leg"], names, aliases) == {"UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R"}
    with pytest.raises(Exception, match="body part 'right_leg' has no joint on this skeleton"):
        expand_parts(["right_leg"], names)                                     # without the rig's names
    with pytest.raises(Exception, match="neither a joint nor a body part"):
        expand_parts(["tail"], names, aliases)
    assert main(["render", str(path), "--highlight", "right_leg", "--frame", "5", "--size", "160x120",
                 "--out", str(tmp_path / "t.png")]) == 0
    capsys.readouterr()
