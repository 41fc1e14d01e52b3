"""The z-buffer rasterizer against brute-force ray casting and analytic silhouettes."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.geometry.camera import Camera
from semvol_cli.synth.raster import rasterize
from semvol_cli.synth.rigs import look_at_rotation

DISTORTION = (-0.25, 0.08, 0.002, -0.001, 0.0)
BODY_OBJ = Path(__file__).resolve().parents[2] / ".." / "shared" / "body" / "base.obj"


def _eye_camera(size=(64, 48), f=60.0, distortion=None):
    """Camera at the world origin looking along +z (camera frame = world frame)."""
    w, h = size
    k = np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
    return Camera(name="eye", size=size, matrix=k,
                  distortions=np.zeros(5) if distortion is None else np.asarray(distortion))


def _look_camera(center, target=(0.0, 0.0, 0.0), size=(160, 120), f=150.0, distortion=None):
    center = np.asarray(center, dtype=float)
    r = look_at_rotation(center, np.asarray(target, dtype=float))
    w, h = size
    k = np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
    return Camera(name="look", size=size, matrix=k, rotation=r, translation=-r @ center,
                  distortions=np.zeros(5) if distortion is None else np.asarray(distortion))


def _pixels(cam):
    u, v = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    return np.stack([u, v], axis=-1).reshape(-1, 2)


def _iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


def _front_triangle(z, x0=-0.3, y0=-0.3, size=0.6):
    """A triangle at depth z facing the eye camera (outward normal along -z)."""
    return np.array([[x0, y0, z], [x0, y0 + size, z], [x0 + size, y0, z]])


def _ray_cast(cam, vertices, faces, cull):
    """Brute force: nearest ray-triangle hit (Moller-Trumbore) through every pixel centre.

    Returns face (P,), t along the unit ray (P,), barycentrics (P, 3) and, per pixel, the gap
    between the two nearest hit distances (inf when fewer than two).
    """
    d = cam.pixel_rays(_pixels(cam))  # (P, 3)
    o = cam.center
    a, b, c = (vertices[faces[:, i]] for i in range(3))  # (F, 3)
    e1, e2 = b - a, c - a
    pv = np.cross(d[:, None, :], e2[None])  # (P, F, 3)
    det = np.einsum("pfk,fk->pf", pv, e1)
    inv = 1.0 / np.where(np.abs(det) > 1e-15, det, np.nan)
    tv = o - a  # (F, 3)
    u = np.einsum("pfk,fk->pf", pv, tv) * inv
    qv = np.cross(tv[None], e1[None])[0]  # (F, 3)
    v = np.einsum("pk,fk->pf", d, qv) * inv
    t = np.einsum("fk,fk->f", e2, qv)[None] * inv
    hit = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    if cull:
        normal = np.cross(e1, e2)
        hit &= (d @ normal.T) < 0  # the ray meets the front side
    t = np.where(hit, t, np.inf)
    order = np.argsort(t, axis=1)
    best = order[:, 0]
    rows = np.arange(d.shape[0])
    tb = t[rows, best]
    second = t[rows, order[:, 1]] if faces.shape[0] > 1 else np.full(d.shape[0], np.inf)
    face = np.where(np.isfinite(tb), best, -1)
    ub, vb = u[rows, best], v[rows, best]
    bary = np.stack([1 - ub - vb, ub, vb], axis=1)
    gap = np.full(d.shape[0], np.inf)
    both = np.isfinite(second)
    gap[both] = second[both] - tb[both]
    return face, tb, bary, gap


def _edge_distance(cam, vertices, faces):
    """(P,) distance in pixels from each pixel centre to the nearest projected triangle edge."""
    uv, _ = cam.project(vertices)
    p = _pixels(cam)[:, None, :]
    best = np.full(p.shape[0], np.inf)
    for i, j in ((0, 1), (1, 2), (2, 0)):
        a, b = uv[faces[:, i]][None], uv[faces[:, j]][None]
        ab = b - a
        s = np.clip(np.einsum("pfk,pfk->pf", p - a, ab) / np.einsum("pfk,pfk->pf", ab, ab), 0, 1)
        dist = np.linalg.norm(p - (a + s[..., None] * ab), axis=-1)
        best = np.minimum(best, dist.min(axis=1))
    return best


# ------------------------------------------------------------------------------------ depth test
def test_the_nearer_of_two_overlapping_triangles_wins_in_either_order():
    cam = _eye_camera()
    near_tri = _front_triangle(2.0, -0.3, -0.3)
    far_tri = _front_triangle(3.0, -0.6, -0.6, size=1.5)
    verts = np.concatenate([near_tri, far_tri])
    for faces in (np.array([[0, 1, 2], [3, 4, 5]]), np.array([[3, 4, 5], [0, 1, 2]])):
        fr = rasterize(cam, verts, faces)
        near_id = int(np.flatnonzero(faces[:, 0] == 0)[0])
        alone_near = rasterize(cam, near_tri, np.array([[0, 1, 2]])).mask
        alone_far = rasterize(cam, far_tri, np.array([[0, 1, 2]])).mask
        assert (alone_near & alone_far).sum() > 50  # they do overlap
        assert np.all(fr.face[alone_near] == near_id)
        assert np.all(fr.face[alone_far & ~alone_near] == 1 - near_id)
        np.testing.assert_allclose(fr.depth[alone_near], 2.0, rtol=1e-12)
        np.testing.assert_allclose(fr.depth[alone_far & ~alone_near], 3.0, rtol=1e-12)
        assert np.all(np.isinf(fr.depth[~fr.mask])) and np.all(fr.face[~fr.mask] == -1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_cube_shows_only_its_faces_towards_the_camera_even_without_culling(seed):
    rng = np.random.default_rng(seed)
    box = trimesh.creation.box(extents=(1.0, 0.8, 0.6))
    verts, faces = np.asarray(box.vertices), np.asarray(box.faces)
    direction = rng.normal(size=3)
    cam = _look_camera(3.5 * direction / np.linalg.norm(direction), size=(120, 90), f=110.0)
    fr = rasterize(cam, verts, faces, cull_backfaces=False)
    normals = np.asarray(box.face_normals)
    centroids = verts[faces].mean(axis=1)
    facing = np.einsum("fk,fk->f", normals, cam.center - centroids) > 0
    shown = np.unique(fr.face[fr.mask])
    assert shown.size >= 2
    assert np.all(facing[shown]), "a face turned away from the camera is visible"
    # the depth matches the analytic ray-box intersection (slab method)
    ray = cam.pixel_rays(_pixels(cam))
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = (lo - cam.center) / ray, (hi - cam.center) / ray
    t_in = np.minimum(t0, t1).max(axis=1)
    t_out = np.maximum(t0, t1).min(axis=1)
    hit = (t_in <= t_out).reshape(cam.height, cam.width)
    assert _iou(hit, fr.mask) > 0.98
    both = (hit & fr.mask).reshape(-1)
    z = (t_in[:, None] * ray @ cam.rotation.T)[:, 2]
    np.testing.assert_allclose(fr.depth.reshape(-1)[both], z[both], rtol=1e-3)


@pytest.mark.parametrize("cull", [True, False])
def test_every_pixel_is_covered_by_exactly_the_nearest_triangle(cull):
    rng = np.random.default_rng(7)
    cam = _eye_camera(size=(40, 30), f=35.0)
    n = 25
    centres = np.stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-0.4, 0.4, n),
                        rng.uniform(1.5, 3.0, n)], axis=1)
    verts = (centres[:, None, :] + rng.normal(0, 0.35, (n, 3, 3))).reshape(-1, 3)
    verts[:, 2] = np.maximum(verts[:, 2], 0.5)  # interpenetrating soup, all in front
    faces = np.arange(3 * n).reshape(n, 3)
    fr = rasterize(cam, verts, faces, cull_backfaces=cull)
    face, t, bary, gap = _ray_cast(cam, verts, faces, cull)
    clear = (_edge_distance(cam, verts, faces) > 0.02) & (gap > 5e-3)
    assert clear.mean() > 0.8 and (face[clear] >= 0).mean() > 0.4
    np.testing.assert_array_equal(fr.face.reshape(-1)[clear], face[clear])
    hit = clear & (face >= 0)
    depth = (t[:, None] * cam.pixel_rays(_pixels(cam)))[:, 2]  # camera frame = world frame
    # vertex images snap to 1/256 px: sub-millimetre depth changes on steep triangles
    np.testing.assert_allclose(fr.depth.reshape(-1)[hit], depth[hit], rtol=1e-3)
    np.testing.assert_allclose(fr.bary.reshape(-1, 3)[hit], bary[hit], atol=5e-3)


def test_interpolated_surface_points_project_back_onto_their_pixel_centres():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    cam = _look_camera((2.0, -1.5, 1.0), distortion=DISTORTION)
    fr = rasterize(cam, np.asarray(sphere.vertices), np.asarray(sphere.faces))
    pix = fr.pixels()
    points = fr.interpolate(np.asarray(sphere.vertices), pix)
    uv, z = cam.project(points)
    centres = np.stack([pix % cam.width, pix // cam.width], axis=1)
    # straight edges between distorted vertex images: far below a pixel off
    assert np.abs(uv - centres).max() < 0.05
    np.testing.assert_allclose(z, fr.depth.reshape(-1)[pix], rtol=1e-3)
    np.testing.assert_allclose(fr.bary.reshape(-1, 3)[pix].sum(axis=1), 1.0, atol=1e-6)


def test_a_large_tilted_plane_has_perspective_correct_depth_everywhere():
    """Two triangles far larger than the image: tiling, clipping and 1/z interpolation."""
    cam = _eye_camera(size=(200, 150), f=120.0)
    # the plane z = 2 + 0.8 x (strongly slanted), corners far outside the view
    corners = np.array([[-6.0, -6.0], [-6.0, 6.0], [6.0, 6.0], [6.0, -6.0]])
    verts = np.column_stack([corners, 2.0 + 0.8 * corners[:, 0] * 0.25])
    verts[:, :2] *= verts[:, 2:3] / 6.0  # keep every corner in front, well outside the image
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    normal = np.cross(verts[1] - verts[0], verts[2] - verts[0])
    if normal[2] > 0:  # face the camera
        faces = faces[:, ::-1]
    fr = rasterize(cam, verts, faces)
    assert fr.mask.all()
    d = cam.pixel_rays(_pixels(cam))
    n = np.cross(verts[1] - verts[0], verts[2] - verts[0])
    t = (verts[0] @ n) / (d @ n)
    np.testing.assert_allclose(fr.depth.reshape(-1), t * d[:, 2], rtol=1e-6)
    points = fr.interpolate(verts)
    np.testing.assert_allclose(points, t[:, None] * d, atol=1e-5)


# ------------------------------------------------------------------------------------ coverage
def test_a_shared_edge_mesh_covers_every_pixel_exactly_once():
    """Top-left fill rule: vertices on pixel centres, no cracks and no double coverage."""
    cam = _eye_camera(size=(40, 30), f=100.0)
    k = cam.matrix
    gx, gy = np.meshgrid(np.arange(4, 36, 4.0), np.arange(3, 27, 4.0))
    px = np.stack([gx.ravel(), gy.ravel()], axis=1)  # integer pixel positions
    verts = np.column_stack([(px[:, 0] - k[0, 2]) / k[0, 0], (px[:, 1] - k[1, 2]) / k[1, 1],
                             np.ones(len(px))])
    nc = gx.shape[1]
    faces = []
    for r in range(gx.shape[0] - 1):
        for c in range(nc - 1):
            a, b, cc, d = r * nc + c, r * nc + c + 1, (r + 1) * nc + c, (r + 1) * nc + c + 1
            faces += [[a, cc, b], [b, cc, d]] if (r + c) % 2 else [[a, d, b], [a, cc, d]]
    faces = np.array(faces)
    count = sum(rasterize(cam, verts, faces[i:i + 1]).mask.astype(int) for i in range(len(faces)))
    whole = rasterize(cam, verts, faces)
    assert count.max() == 1
    np.testing.assert_array_equal(count == 1, whole.mask)
    x0, x1, y0, y1 = gx.min(), gx.max(), gy.min(), gy.max()
    assert np.all(whole.mask[int(y0) + 1:int(y1), int(x0) + 1:int(x1)])
    assert whole.mask.sum() == (x1 - x0) * (y1 - y0)  # half-open box: left and top edges only
    x0, x1, y0, y1 = int(x0), int(x1), int(y0), int(y1)
    assert np.all(whole.mask[y0, x0:x1]) and np.all(whole.mask[y0:y1, x0])  # top, left: in
    assert not whole.mask[y1].any() and not whole.mask[:, x1].any()  # bottom, right: out


def test_sphere_silhouette_matches_the_analytic_projected_disk():
    centre, radius = np.array([0.3, -0.2, 0.1]), 0.6
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    verts = np.asarray(sphere.vertices) + centre
    for distortion in (None, DISTORTION):
        cam = _look_camera((3.0, 1.0, 1.5), target=(0.0, 0.0, 0.3), distortion=distortion)
        fr = rasterize(cam, verts, np.asarray(sphere.faces))
        d = cam.pixel_rays(_pixels(cam))
        oc = centre - cam.center
        along = d @ oc
        disk = ((oc @ oc - along**2) <= radius**2).reshape(cam.height, cam.width)
        assert disk.sum() > 2000
        assert _iou(fr.mask, disk) > 0.98


@pytest.mark.skipif(not BODY_OBJ.is_file(), reason="shared/body/base.obj is not beside the clone")
def test_the_body_mesh_silhouette_matches_a_fillpoly_reference():
    """The real body (26 756 triangles, many overlapping front faces) against cv2.fillPoly."""
    verts, quads = [], []
    for line in BODY_OBJ.read_text().splitlines():
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            quads.append([int(t.split("/")[0]) - 1 for t in line.split()[1:]])
    v = np.array(verts)[:13380]
    q = np.array([f for f in quads if len(f) == 4 and max(f) < 13380])
    faces = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    v = np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=1) * 0.1  # dm, Y up -> m, Z up
    v[:, 2] -= v[:, 2].min()
    cam = _look_camera((2.5, -3.0, 1.4), target=(0.0, 0.0, 0.85), size=(320, 240), f=400.0,
                       distortion=(-0.12, 0.04, 0.0, 0.0, 0.0))
    fr = rasterize(cam, v, faces)
    # reference: front faces painted one by one (one call would fill by the even-odd rule) at 4x
    uv, _ = cam.project(v)
    p = uv[faces]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    front = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    fine = np.zeros((cam.height * 4, cam.width * 4), np.uint8)
    for tri in np.rint(p[front] * 1024).astype(np.int32):
        cv2.fillPoly(fine, [tri], 1, lineType=cv2.LINE_8, shift=8)
    ref = fine[::4, ::4].astype(bool)
    assert fr.mask.sum() > 3000
    assert (fr.mask & ~ref).sum() <= 3  # OpenCV also fills pixels an edge passes near: ref >= ours
    assert _iou(fr.mask, ref) > 0.97
    # every visible face points at the camera
    n = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    shown = fr.face[fr.mask]
    towards = np.einsum("fk,fk->f", n[shown], cam.center - v[faces[shown, 0]])
    assert np.all(towards > 0)


# ------------------------------------------------------------------------------------ culling
def test_back_faces_are_culled_and_drawn_both_sides_on_request():
    cam = _eye_camera()
    tri = _front_triangle(2.0)
    front = rasterize(cam, tri, np.array([[0, 1, 2]]))
    back = rasterize(cam, tri, np.array([[0, 2, 1]]))
    both = rasterize(cam, tri, np.array([[0, 2, 1]]), cull_backfaces=False)
    assert front.mask.sum() > 100
    assert not back.mask.any()
    np.testing.assert_array_equal(both.mask, front.mask)
    np.testing.assert_allclose(both.bary[front.mask], front.bary[front.mask][:, [0, 2, 1]],
                               atol=1e-6)
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.4)
    inside_out = np.asarray(sphere.faces)[:, ::-1]
    verts = np.asarray(sphere.vertices) + [0.0, 0.0, 2.0]
    outside = rasterize(cam, verts, np.asarray(sphere.faces))
    inner = rasterize(cam, verts, inside_out)  # shows the far half from inside, only that
    assert outside.mask.sum() > 200
    assert np.all(inner.depth[inner.mask] > outside.depth[inner.mask])
    assert inner.mask.sum() > 200


def test_triangles_behind_the_camera_or_inside_near_are_dropped():
    cam = _eye_camera()
    tri = _front_triangle(2.0)
    straddling = tri.copy()
    straddling[0, 2] = -1.0
    assert not rasterize(cam, straddling, np.array([[0, 1, 2]])).mask.any()
    assert not rasterize(cam, tri * [1, 1, -1], np.array([[0, 2, 1]]),
                         cull_backfaces=False).mask.any()
    close = _front_triangle(0.04)
    assert not rasterize(cam, close, np.array([[0, 1, 2]]), near=0.05).mask.any()
    assert rasterize(cam, close, np.array([[0, 1, 2]]), near=0.01).mask.any()


def test_lens_distortion_is_honoured():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.35)
    verts = np.asarray(sphere.vertices) + [0.9, 0.5, 0.4]  # towards a corner of the image
    faces = np.asarray(sphere.faces)
    cam = _look_camera((3.0, 0.0, 0.5), distortion=(-0.35, 0.1, 0.0, 0.0, 0.0))
    plain = _look_camera((3.0, 0.0, 0.5))
    fr = rasterize(cam, verts, faces)
    # vertices well inside the visible side land inside the mask
    facing = np.einsum("vk,vk->v", np.asarray(sphere.vertex_normals),
                       cam.center - verts) / np.linalg.norm(cam.center - verts, axis=1) > 0.3
    uv, _ = cam.project(verts[facing])
    ij = np.rint(uv).astype(int)
    assert ij.shape[0] > 100
    assert np.all(fr.mask[ij[:, 1], ij[:, 0]])
    assert _iou(fr.mask, rasterize(plain, verts, faces).mask) < 0.9


# ------------------------------------------------------------------------------------ contract
def test_rasterize_is_deterministic_and_shapes_follow_the_camera():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    cam = _look_camera((2.0, 1.0, 1.0), size=(90, 70), distortion=DISTORTION)
    a = rasterize(cam, np.asarray(sphere.vertices), np.asarray(sphere.faces))
    b = rasterize(cam, np.asarray(sphere.vertices), np.asarray(sphere.faces))
    assert a.shape == (70, 90) and a.bary.shape == (70, 90, 3)
    assert a.face.dtype == np.int32 and a.depth.dtype == np.float64
    for name in ("depth", "face", "bary"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_rasterize_rejects_bad_input():
    cam = _eye_camera()
    tri = _front_triangle(2.0)
    with pytest.raises(ShapeError, match="vertices"):
        rasterize(cam, tri[:, :2], np.array([[0, 1, 2]]))
    with pytest.raises(ShapeError, match="faces"):
        rasterize(cam, tri, np.array([0, 1, 2]))
    with pytest.raises(ShapeError, match="0..2"):
        rasterize(cam, tri, np.array([[0, 1, 3]]))
    with pytest.raises(ShapeError, match="integer"):
        rasterize(cam, tri, np.array([[0.0, 1.0, 2.0]]))
    with pytest.raises(ParameterError, match="near"):
        rasterize(cam, tri, np.array([[0, 1, 2]]), near=0.0)
    empty = rasterize(cam, tri, np.zeros((0, 3), dtype=int))
    assert not empty.mask.any() and empty.pixels().size == 0
