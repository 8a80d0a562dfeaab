"""Appearance variation: what a scene looks like and how each frame is exposed.

A :class:`SceneLook` (one per world) fixes the ground materials, the sun, the ambient
and diffuse light shares and the per-object colour and texture choices; a
:class:`FrameLook` (one per frame) jitters the light colour and models the sensor:
exposure, contrast, gamma, white balance, blur and noise. Both are drawn from seeds,
so the same seeds give the same pixels. The aim is that a model cannot learn an
occluder's class from its colour: every kind is drawn from several textures, tinted,
and lit differently from scene to scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from coglance.sim.textures import VARIANTS, Ground
from coglance.world import Scenario

__all__ = ["FrameLook", "SceneLook"]

_GROUNDS = {
    Scenario.CONSTRUCTION: (
        Ground.GRAVEL,
        Ground.DIRT,
        Ground.ASPHALT,
        Ground.GRASS,
        Ground.MUD,
        Ground.SAND,
    ),
    Scenario.BRUSH: (Ground.DRY_GRASS, Ground.GRASS, Ground.DIRT, Ground.LEAF_LITTER, Ground.SAND),
}


@dataclass(frozen=True, kw_only=True)
class SceneLook:
    """Per-scene appearance.

    ``sun_azimuth_deg`` is a compass bearing, ``sun_elevation_deg`` above the horizon;
    ``ambient``/``diffuse``/``specular`` are TinyRenderer's light coefficients.
    ``patches`` (second ground material) cover about ``patch_fraction`` of the ground.
    """

    seed: int
    ground: Ground
    ground_variant: int
    ground_tint: tuple[float, float, float]
    patch: Ground
    patch_variant: int
    patch_fraction: float
    sun_azimuth_deg: float
    sun_elevation_deg: float
    ambient: float
    diffuse: float
    specular: float
    sky_top: tuple[float, float, float]
    sky_horizon: tuple[float, float, float]
    color_jitter: float
    shadows: bool = True

    @classmethod
    def sample(cls, seed: int, scenario: Scenario | None) -> SceneLook:
        rng = np.random.default_rng([int(seed), 101])
        grounds = _GROUNDS[scenario or Scenario.CONSTRUCTION]
        g = grounds[int(rng.integers(len(grounds)))]
        others = [x for x in grounds if x is not g]
        overcast = bool(rng.random() < 0.25)
        haze = float(rng.uniform(0.0, 0.2))
        elevation = float(rng.uniform(25, 75))
        # lit level ground sits near ``brightness``; the sun's share sets the contrast
        brightness = float(rng.uniform(0.85, 1.0))
        ambient = float(rng.uniform(0.6, 0.75) if overcast else rng.uniform(0.35, 0.5))
        return cls(
            seed=int(seed),
            ground=g,
            ground_variant=int(rng.integers(VARIANTS)),
            ground_tint=_tint(rng, 0.12),
            patch=others[int(rng.integers(len(others)))],
            patch_variant=int(rng.integers(VARIANTS)),
            patch_fraction=float(rng.uniform(0.05, 0.3)),
            sun_azimuth_deg=float(rng.uniform(0, 360)),
            sun_elevation_deg=elevation,
            ambient=ambient,
            diffuse=(brightness - ambient) / math.sin(math.radians(elevation)),
            specular=float(rng.uniform(0.0, 0.06)),
            sky_top=(0.35 + haze, 0.55 + haze, 0.85),
            sky_horizon=(0.75 + haze, 0.8 + haze * 0.5, 0.88),
            color_jitter=float(rng.uniform(0.05, 0.15)),
            shadows=not overcast,
        )

    @property
    def sun_direction(self) -> np.ndarray:
        """Unit ENU vector pointing towards the sun."""
        az = math.radians(self.sun_azimuth_deg)
        el = math.radians(self.sun_elevation_deg)
        return np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])

    @property
    def shade(self) -> float:
        """Brightness of sunless ground relative to lit ground (for cast shadows)."""
        lit = self.ambient + self.diffuse * float(self.sun_direction[2])
        return self.ambient / lit

    def to_json(self) -> dict[str, object]:
        return {
            "seed": self.seed,
            "ground": self.ground.value,
            "patch": self.patch.value,
            "sun_azimuth_deg": round(self.sun_azimuth_deg, 2),
            "sun_elevation_deg": round(self.sun_elevation_deg, 2),
            "ambient": round(self.ambient, 3),
            "diffuse": round(self.diffuse, 3),
            "shadows": self.shadows,
        }


_NOISE_PAD = 64
_NOISE_BANKS: dict[tuple[int, int], np.ndarray] = {}


def _noise_bank(h: int, w: int) -> np.ndarray:
    """Unit Gaussian noise ``(h + pad, w + pad, 3)`` float32, the same in every process."""
    key = (h, w)
    if key not in _NOISE_BANKS:
        rng = np.random.default_rng([h, w, 505])
        _NOISE_BANKS[key] = rng.standard_normal(
            (h + _NOISE_PAD, w + _NOISE_PAD, 3), dtype=np.float32
        )
    return _NOISE_BANKS[key]


def _tint(rng: np.random.Generator, amount: float) -> tuple[float, float, float]:
    t = np.clip(1.0 + rng.uniform(-amount, amount, 3), 0.5, 1.3)
    return (float(t[0]), float(t[1]), float(t[2]))


@dataclass(frozen=True, kw_only=True)
class FrameLook:
    """Per-frame light colour and sensor model (applied by :meth:`expose`)."""

    light_rgb: tuple[float, float, float]
    exposure: float
    contrast: float
    gamma: float
    white_balance: tuple[float, float, float]
    blur_sigma_px: float
    noise_sigma: float
    noise_seed: int

    @classmethod
    def sample(cls, seed: int) -> FrameLook:
        rng = np.random.default_rng([int(seed), 202])
        warm = float(rng.uniform(-0.12, 0.12))
        return cls(
            light_rgb=(1.0 + warm, 1.0, 1.0 - warm),
            exposure=float(rng.uniform(0.85, 1.12)),
            contrast=float(rng.uniform(0.88, 1.12)),
            gamma=float(rng.uniform(0.88, 1.12)),
            white_balance=_tint(rng, 0.06),
            blur_sigma_px=float(rng.choice([0.0, 0.0, rng.uniform(0.4, 0.9)])),
            noise_sigma=float(rng.uniform(1.0, 6.0)),
            noise_seed=int(rng.integers(2**31 - 1)),
        )

    @classmethod
    def neutral(cls) -> FrameLook:
        """No jitter and no noise: the renderer's pixels as drawn."""
        return cls(
            light_rgb=(1.0, 1.0, 1.0),
            exposure=1.0,
            contrast=1.0,
            gamma=1.0,
            white_balance=(1.0, 1.0, 1.0),
            blur_sigma_px=0.0,
            noise_sigma=0.0,
            noise_seed=0,
        )

    def expose(self, rgb: np.ndarray) -> np.ndarray:
        """Apply the sensor model to an ``(h, w, 3)`` ``uint8`` image; returns ``uint8``.

        Tone (exposure × white balance, contrast, gamma) goes through a per-channel
        lookup table, then optional Gaussian blur, then additive Gaussian noise: a
        window, at a seeded random offset, of a fixed bank of unit Gaussian noise (a
        fresh draw per frame would cost more than the rest of the frame's post).
        """
        if self == FrameLook.neutral():
            return rgb
        x = np.arange(256, dtype=np.float64) / 255.0
        lut = np.empty((256, 3), dtype=np.uint8)
        for c in range(3):
            y = x * self.exposure * self.white_balance[c]
            y = np.clip((y - 0.5) * self.contrast + 0.5, 0.0, 1.0) ** self.gamma
            lut[:, c] = np.clip(np.rint(y * 255.0), 0, 255).astype(np.uint8)
        out = cv2.LUT(rgb, lut.reshape(256, 1, 3))
        if self.blur_sigma_px > 0:
            out = cv2.GaussianBlur(out, (0, 0), self.blur_sigma_px)
        if self.noise_sigma > 0:
            h, w = out.shape[:2]
            bank = _noise_bank(h, w)
            rng = np.random.default_rng(self.noise_seed)
            dy, dx = (int(v) for v in rng.integers(0, _NOISE_PAD, 2))
            x = cv2.scaleAdd(
                bank[dy : dy + h, dx : dx + w], self.noise_sigma, out.astype(np.float32)
            )
            out = np.rint(np.clip(x, 0.0, 255.0, out=x)).astype(np.uint8)
        return out

    def to_json(self) -> dict[str, object]:
        return {
            "light_rgb": [round(v, 3) for v in self.light_rgb],
            "exposure": round(self.exposure, 3),
            "contrast": round(self.contrast, 3),
            "gamma": round(self.gamma, 3),
            "white_balance": [round(v, 3) for v in self.white_balance],
            "blur_sigma_px": round(self.blur_sigma_px, 3),
            "noise_sigma": round(self.noise_sigma, 3),
        }
