"""Drawing a world with pybullet's TinyRenderer: RGB plus an instance-id image.

TinyRenderer is pybullet's headless CPU rasteriser: it needs no display or GPU and
gives a per-body segmentation buffer alongside the colour image. One
:class:`SceneRenderer` owns two pybullet ``DIRECT`` clients — the scene, and the people
and distractors alone (for their unoccluded, *amodal* masks, from which a visible
fraction follows) — and keeps a world loaded across frames; :func:`shared_renderer`
gives one per process.

What is drawn: every part of every object as a textured mesh (merged per object,
surface and colour), a tiled textured ground with patches of a second material, cast
shadows of every object on the ground built as darker ground decals along the sun
direction (TinyRenderer's own shadow map only dims diffuse light by 20 % and is
centred on the world origin, so it is not used), and a sky gradient behind
everything. Lighting comes from the scene's sun (direction, ambient/diffuse/specular
shares) and the frame's light colour; the frame's sensor model is applied last.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pybullet as pb
import shapely
from shapely.geometry import MultiPoint, Polygon
from shapely.geometry.polygon import orient

from coglance.errors import SimulationError
from coglance.sim.appearance import FrameLook, SceneLook
from coglance.sim.camera import Camera
from coglance.sim.parts import Mesh, Part, Role, Surface
from coglance.sim.textures import VARIANTS, TextureKey, write_bank
from coglance.sim.world import World

__all__ = ["Rendered", "SceneRenderer", "render", "shared_renderer"]

_GROUND_TILE_M = 10.0
_GROUND_TEX_M = 4.0
_UV0 = 512.0


@dataclass(frozen=True)
class Rendered:
    """One rendered frame.

    ``rgb``: ``(h, w, 3)`` ``uint8`` after the sensor model. ``instance``: ``(h, w)``
    ``int32`` instance ids of the world's objects, ``0`` for ground and sky.
    ``amodal``: ``(h, w)`` ``int32`` instance ids of people and distractors drawn with
    nothing else in the scene (``None`` when not asked for).
    """

    rgb: np.ndarray
    instance: np.ndarray
    amodal: np.ndarray | None
    camera: Camera
    look: FrameLook


def _ground_mesh(bounds: Sequence[float], origin: np.ndarray) -> Mesh:
    x0, y0, x1, y1 = bounds
    xs = np.linspace(x0, x1, max(2, int(np.ceil((x1 - x0) / _GROUND_TILE_M)) + 1))
    ys = np.linspace(y0, y1, max(2, int(np.ceil((y1 - y0) / _GROUND_TILE_M)) + 1))
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    verts = np.column_stack([gx.ravel() - origin[0], gy.ravel() - origin[1], np.zeros(gx.size)])
    uvs = np.column_stack([gx.ravel(), gy.ravel()]) / _GROUND_TEX_M + _UV0
    ny = len(ys)
    idx = []
    for i in range(len(xs) - 1):
        for j in range(ny - 1):
            a = i * ny + j
            b, c, d = a + 1, a + ny, a + ny + 1
            idx += [(a, c, d), (a, d, b)]
    normals = np.tile([0.0, 0.0, 1.0], (len(verts), 1))
    return Mesh(verts, normals, uvs, np.array(idx, dtype=np.int64))


def _flat_mesh(polys: Sequence[Polygon], up_m: float, origin: np.ndarray) -> Mesh | None:
    """Convex polygons as fans at ``up_m`` with ground-aligned texture coordinates.

    Fans from the centroid keep triangles compact: TinyRenderer scans each triangle's
    bounding box, so slivers would cost far more than their area.
    """
    tris: list[np.ndarray] = []
    for poly in polys:
        if poly.is_empty or poly.area < 1e-3:
            continue
        ring = np.asarray(orient(poly, 1.0).exterior.coords)[:-1]
        c = ring.mean(axis=0)
        nxt = np.roll(ring, -1, axis=0)
        tris.append(np.stack([np.broadcast_to(c, ring.shape), ring, nxt], axis=1).reshape(-1, 2))
    if not tris:
        return None
    xy = np.concatenate(tris)
    v = np.column_stack([xy[:, 0] - origin[0], xy[:, 1] - origin[1], np.full(len(xy), up_m)])
    uvs = xy / _GROUND_TEX_M + _UV0
    idx = np.arange(len(xy), dtype=np.int64).reshape(-1, 3)
    return Mesh(v, np.tile([0.0, 0.0, 1.0], (len(xy), 1)), uvs, idx)


def _patches(world: World, look: SceneLook) -> list[Polygon]:
    """Convex blobs of the second ground material covering about ``patch_fraction``."""
    rng = np.random.default_rng([look.seed, 303])
    x0, y0, x1, y1 = world.ground_bounds
    want = look.patch_fraction * (x1 - x0) * (y1 - y0)
    out: list[Polygon] = []
    got = 0.0
    while got < want and len(out) < 300:
        c = rng.uniform([x0, y0], [x1, y1])
        r = float(rng.uniform(3.0, 12.0))
        ang = np.sort(rng.uniform(0, 2 * np.pi, 10))
        rad = r * rng.uniform(0.6, 1.2, 10)
        hull = MultiPoint(
            np.column_stack([c[0] + rad * np.cos(ang), c[1] + rad * np.sin(ang)])
        ).convex_hull
        out.append(hull)  # type: ignore[arg-type]
        got += hull.area
    return out


def _shadows(meshes: Sequence[tuple[Part, Mesh]], sun: np.ndarray) -> list[Polygon]:
    """Convex ground shadows of an object's parts along ``sun`` (unit vector to the sun).

    ``meshes`` pairs each part with its mesh in ENU coordinates. Parts are grouped by
    role (crown lobes together, a vehicle's boxes together) and each group casts the
    convex hull of its vertices' shadows: overlapping decals would each be shaded.
    Thin parts under 0.15 m across (trunks, posts, poles) cast none.
    """
    groups: dict[Role, list[np.ndarray]] = {}
    for p, m in meshes:
        if p.role is Role.FLAT or p.top_up_m < 0.05:
            continue
        if p.role is Role.THIN and p.extents_m()[0] < 0.15:
            continue
        v = m.vertices
        up = np.clip(v[:, 2], 0.0, None)
        groups.setdefault(p.role, []).append(v[:, :2] - up[:, None] * (sun[:2] / sun[2]))
    out = []
    for pts in groups.values():
        xy = np.concatenate(pts).astype(np.float32)
        hull = cv2.convexHull(xy).reshape(-1, 2).astype(float)
        if len(hull) >= 3:
            poly = Polygon(hull)
            if poly.is_valid and poly.area > 1e-3:
                out.append(shapely.simplify(poly, 0.03))
    return out


class _Client:
    """One pybullet DIRECT client with the texture bank loaded and a uid → instance LUT."""

    def __init__(self, texture_paths: dict[TextureKey, Path]) -> None:
        self.cid = pb.connect(pb.DIRECT)
        if self.cid < 0:
            raise SimulationError("pybullet could not open a DIRECT client")
        self.paths = texture_paths
        self.tex: dict[TextureKey, int] = {}
        self.lut = np.zeros(1, dtype=np.int32)
        self.reset()

    def reset(self) -> None:
        pb.resetSimulation(physicsClientId=self.cid)
        self.tex = {}
        self.instance_of: list[int] = []
        self.rgba: list[list[float]] = []
        self.spheres: list[tuple[float, float, float, float]] = []  # ENU centre, radius
        self.shown = np.ones(0, dtype=bool)

    def texture(self, key: TextureKey) -> int:
        if key not in self.tex:
            self.tex[key] = pb.loadTexture(str(self.paths[key]), physicsClientId=self.cid)
        return self.tex[key]

    def add(
        self,
        mesh: Mesh,
        *,
        color: Sequence[float],
        texture: TextureKey,
        instance: int,
        cull: bool = True,
    ) -> None:
        """Add a body; ``cull`` lets :meth:`cull` hide it when it is out of view."""
        rgba = [float(color[0]), float(color[1]), float(color[2]), 1.0]
        vs = pb.createVisualShape(
            pb.GEOM_MESH,
            vertices=mesh.vertices.tolist(),
            indices=mesh.indices.ravel().tolist(),
            normals=mesh.normals.tolist(),
            uvs=mesh.uvs.tolist(),
            rgbaColor=rgba,
            physicsClientId=self.cid,
        )
        uid = pb.createMultiBody(baseVisualShapeIndex=vs, physicsClientId=self.cid)
        pb.changeVisualShape(
            uid, -1, textureUniqueId=self.texture(texture), physicsClientId=self.cid
        )
        while len(self.instance_of) <= uid:
            self.instance_of.append(0)
            self.rgba.append(rgba)
            self.spheres.append((0.0, 0.0, 0.0, np.inf))
        self.instance_of[uid] = instance
        self.rgba[uid] = rgba
        if cull:
            lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
            c = (lo + hi) / 2.0
            self.spheres[uid] = (
                float(c[0]),
                float(c[1]),
                float(c[2]),
                float(np.linalg.norm(hi - lo) / 2),
            )

    def finish(self) -> None:
        self.lut = np.array([*self.instance_of, 0], dtype=np.int32)
        self.shown = np.ones(len(self.instance_of), dtype=bool)
        self._spheres = np.array(self.spheres).reshape(-1, 4)

    def cull(self, camera: Camera, origin: np.ndarray) -> None:
        """Hide the bodies whose bounding sphere is out of ``camera``'s view.

        TinyRenderer transforms every triangle of every body it draws, in view or not,
        but skips a body whose colour has zero alpha; only bodies whose visibility
        changed since the last frame are touched.
        """
        if not len(self.shown):
            return
        sph = self._spheres
        finite = np.isfinite(sph[:, 3])
        uv, z = camera.project(sph[:, :3] + origin)
        k = camera.intrinsics
        r = np.where(finite, sph[:, 3], 0.0)
        # a sphere at depth z > r spans at most f·r / sqrt(z² − r²) pixels from its centre
        rpx = r * max(k.fx_px, k.fy_px) / np.sqrt(np.maximum(z * z - r * r, 1e-9))
        visible = (z > -r) & (
            (z <= r)
            | (
                (uv[:, 0] > -rpx)
                & (uv[:, 0] < k.width_px + rpx)
                & (uv[:, 1] > -rpx)
                & (uv[:, 1] < k.height_px + rpx)
            )
        )
        visible |= ~finite
        for uid in np.nonzero(visible != self.shown)[0]:
            rgba = self.rgba[uid] if visible[uid] else [*self.rgba[uid][:3], 0.0]
            pb.changeVisualShape(int(uid), -1, rgbaColor=rgba, physicsClientId=self.cid)
        self.shown = visible

    def close(self) -> None:
        if pb.isConnected(self.cid):
            pb.disconnect(self.cid)


def _merge(meshes: Sequence[Mesh]) -> Mesh:
    if len(meshes) == 1:
        return meshes[0]
    offs = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return Mesh(
        np.concatenate([m.vertices for m in meshes]),
        np.concatenate([m.normals for m in meshes]),
        np.concatenate([m.uvs for m in meshes]),
        np.concatenate([m.indices + o for m, o in zip(meshes, offs, strict=True)]),
    )


class SceneRenderer:
    """A world loaded into TinyRenderer, ready to draw any camera.

    Parameters
    ----------
    near_m, far_m
        Clipping distances of every camera, metres.
    """

    def __init__(self, *, near_m: float = 0.1, far_m: float = 300.0) -> None:
        self.near_m = near_m
        self.far_m = far_m
        self._tmp = Path(tempfile.mkdtemp(prefix="coglance-sim-tex-"))
        atexit.register(shutil.rmtree, self._tmp, True)
        paths = dict(write_bank(self._tmp))
        self._scene = _Client(paths)
        self._targets = _Client(paths)
        self.world: World | None = None
        self.look: SceneLook | None = None
        self._origin = np.zeros(3)
        self._target_points = np.zeros((0, 3))

    # -- loading ----------------------------------------------------------------------
    def load(self, world: World, look: SceneLook | None = None) -> None:
        """Build ``world`` (replacing what was loaded) with appearance ``look``.

        ``look`` defaults to :meth:`SceneLook.sample` of the world's seed and scenario.
        """
        look = look if look is not None else SceneLook.sample(world.seed or 0, world.scenario)
        self.world = None  # until the new one is completely built
        x0, y0, x1, y1 = world.ground_bounds
        self._origin = np.array([(x0 + x1) / 2.0, (y0 + y1) / 2.0, 0.0])
        self._scene.reset()
        self._targets.reset()
        rng = np.random.default_rng([look.seed, 404])
        objects: list[tuple[int, Sequence[Part], bool]] = [
            (o.instance_id, o.parts, False) for o in world.occluders
        ]
        objects += [(d.instance_id, d.parts, True) for d in world.distractors]
        objects += [(p.instance_id, p.parts, True) for p in world.people]
        shadows: list[Polygon] = []
        targets = []
        for iid, parts, is_target in objects:
            meshes = self._add_object(iid, parts, rng, look, to_targets=is_target)
            if look.shadows:
                shadows += _shadows(meshes, look.sun_direction)
            if is_target:
                # feet and head: enough to tell whether it can be in a camera's view
                top = max(p.top_up_m for p in parts)
                foot = np.array([parts[0].east_m, parts[0].north_m, 0.0])
                targets += [foot, foot + np.array([0.0, 0.0, top])]
        self._target_points = np.array(targets).reshape(-1, 3)
        # Flat layers just above the ground: shadows on the ground, patches of a second
        # material, shadows on the patches. They are added top layer first and the
        # ground last, so each pixel is shaded once: TinyRenderer draws bodies in order
        # and skips fragments behind what is already drawn.
        ground_key: TextureKey = (look.ground, look.ground_variant)
        patch_key: TextureKey = (look.patch, look.patch_variant)
        tint = np.asarray(look.ground_tint)
        patches = _patches(world, look)
        cut: list[Polygon] = []
        if shadows and patches:
            tree = shapely.STRtree(patches)
            for s in shadows:
                for j in tree.query(s, predicate="intersects"):
                    q = s.intersection(patches[int(j)])
                    if q.geom_type == "Polygon" and q.area > 1e-3:
                        cut.append(q)
        layers: list[tuple[list[Polygon], float, np.ndarray, TextureKey]] = [
            (cut, 0.006, tint * look.shade, patch_key),
            (patches, 0.004, tint, patch_key),
            (shadows, 0.002, tint * look.shade, ground_key),
        ]
        for polys, up, color, key in layers:
            m = _flat_mesh(polys, up, self._origin)
            if m is not None:
                self._scene.add(m, color=color, texture=key, instance=0, cull=False)
        self._scene.add(
            _ground_mesh(world.ground_bounds, self._origin),
            color=look.ground_tint,
            texture=ground_key,
            instance=0,
            cull=False,
        )
        self._scene.finish()
        self._targets.finish()
        self.world = world
        self.look = look

    def _add_object(
        self,
        instance: int,
        parts: Sequence[Part],
        rng: np.random.Generator,
        look: SceneLook,
        *,
        to_targets: bool,
    ) -> list[tuple[Part, Mesh]]:
        gain = 1.0 + float(rng.uniform(-look.color_jitter, look.color_jitter))
        groups: dict[tuple[Surface, tuple[float, ...], int], list[Mesh]] = {}
        in_enu = []
        for p in parts:
            variant = int(rng.integers(VARIANTS))
            key = (p.surface, p.color_rgb, variant)
            m = p.mesh()
            in_enu.append((p, Mesh(m.vertices + p.anchor, m.normals, m.uvs, m.indices)))
            moved = Mesh(m.vertices + (p.anchor - self._origin), m.normals, m.uvs, m.indices)
            groups.setdefault(key, []).append(moved)
        for (surface, color, variant), meshes in groups.items():
            tint = np.clip(np.asarray(color) * gain * (1.0 + rng.uniform(-0.04, 0.04, 3)), 0.0, 1.0)
            merged = _merge(meshes)
            self._scene.add(merged, color=tint, texture=(surface, variant), instance=instance)
            if to_targets:
                self._targets.add(merged, color=tint, texture=(surface, variant), instance=instance)
        return in_enu

    # -- drawing ------------------------------------------------------------------
    def _draw(
        self, client: _Client, camera: Camera, look: FrameLook
    ) -> tuple[np.ndarray, np.ndarray]:
        assert self.look is not None
        w, h = camera.width_px, camera.height_px
        client.cull(camera, self._origin)
        _, _, rgba, _, seg = pb.getCameraImage(
            w,
            h,
            viewMatrix=camera.view_matrix_gl(origin_enu=self._origin),
            projectionMatrix=camera.projection_matrix_gl(near_m=self.near_m, far_m=self.far_m),
            renderer=pb.ER_TINY_RENDERER,
            lightDirection=self.look.sun_direction.tolist(),
            lightColor=list(look.light_rgb),
            lightAmbientCoeff=self.look.ambient,
            lightDiffuseCoeff=self.look.diffuse,
            lightSpecularCoeff=self.look.specular,
            shadow=0,
            physicsClientId=client.cid,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3]
        seg = np.asarray(seg, dtype=np.int32).reshape(h, w)
        return rgb, seg

    def render(
        self, camera: Camera, look: FrameLook | None = None, *, amodal: bool = True
    ) -> Rendered:
        """Draw the loaded world from ``camera``.

        Parameters
        ----------
        camera
            Intrinsics and ENU pose.
        look
            Light colour and sensor model; ``None`` = :meth:`FrameLook.neutral`.
        amodal
            Also draw people and distractors alone (needed for visible fractions);
            skipped automatically when none of them can be in view.
        """
        if self.world is None or self.look is None:
            raise SimulationError("no world loaded; call SceneRenderer.load(world) first")
        look = look if look is not None else FrameLook.neutral()
        rgb, seg = self._draw(self._scene, camera, look)
        instance = self._scene.lut[seg]  # seg -1 (nothing drawn) → the LUT's last entry, 0
        sky = seg < 0
        if sky.any():
            rgb = rgb.copy()
            rgb[sky] = self._sky(camera, sky)
        targets = None
        if amodal and self._targets_maybe_visible(camera):
            _, tseg = self._draw(self._targets, camera, FrameLook.neutral())
            targets = self._targets.lut[tseg]
        elif amodal:
            targets = np.zeros_like(instance)
        return Rendered(
            rgb=look.expose(np.ascontiguousarray(rgb)),
            instance=instance,
            amodal=targets,
            camera=camera,
            look=look,
        )

    def _targets_maybe_visible(self, camera: Camera) -> bool:
        if not len(self._target_points):
            return False
        uv, z = camera.project(self._target_points)
        m = 0.5 * max(camera.width_px, camera.height_px)
        inside = (
            (z > self.near_m)
            & (uv[:, 0] > -m)
            & (uv[:, 0] < camera.width_px + m)
            & (uv[:, 1] > -m)
            & (uv[:, 1] < camera.height_px + m)
        )
        return bool(inside.any())

    def _sky(self, camera: Camera, sky: np.ndarray) -> np.ndarray:
        assert self.look is not None
        rows, cols = np.nonzero(sky)
        rays = camera.pixel_rays(np.column_stack([cols + 0.5, rows + 0.5]))
        t = np.clip(rays[:, 2] / 0.5, 0.0, 1.0)[:, None]
        c = np.asarray(self.look.sky_horizon) * (1 - t) + np.asarray(self.look.sky_top) * t
        return np.clip(np.rint(c * 255.0), 0, 255).astype(np.uint8)

    def close(self) -> None:
        self._scene.close()
        self._targets.close()
        shutil.rmtree(self._tmp, ignore_errors=True)


_SHARED: SceneRenderer | None = None


def shared_renderer() -> SceneRenderer:
    """This process's renderer (created on first use; reused across worlds and frames)."""
    global _SHARED
    if _SHARED is None:
        _SHARED = SceneRenderer()
    return _SHARED


def render(
    world: World,
    camera: Camera,
    look: FrameLook | None = None,
    *,
    scene_look: SceneLook | None = None,
) -> Rendered:
    """Draw ``world`` from ``camera`` with the process's shared renderer.

    The world is (re)loaded only when it is not the one already loaded.
    """
    r = shared_renderer()
    if r.world is not world or (scene_look is not None and scene_look != r.look):
        r.load(world, scene_look)
    return r.render(camera, look)
