"""Procedural, tileable textures for the simulated world (pure numpy + OpenCV).

The bank is generated from a fixed seed, so every process draws the same texels and a
dataset is byte-identical whatever the number of workers. Object textures are mostly
grey-level detail (bark grain, corrugation, brick courses, leaf clumps) that the part's
colour multiplies; camouflage, hi-vis and the ground materials carry their own colours.
Each family has :data:`VARIANTS` variants.
"""

from __future__ import annotations

import enum
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from coglance.sim.parts import Surface

__all__ = ["VARIANTS", "Ground", "TextureKey", "texture_bank", "write_bank"]

#: Variants per texture family.
VARIANTS = 3
_SIZE = 128
_BANK_SEED = 20240917


class Ground(enum.Enum):
    """Ground materials a scene is laid on."""

    GRASS = "grass"
    DRY_GRASS = "dry_grass"
    DIRT = "dirt"
    GRAVEL = "gravel"
    SAND = "sand"
    ASPHALT = "asphalt"
    MUD = "mud"
    LEAF_LITTER = "leaf_litter"


#: ``(family, variant)``: a Surface or Ground and an index below VARIANTS.
TextureKey = tuple[Surface | Ground, int]


def _noise(rng: np.random.Generator, cells: int, size: int = _SIZE) -> np.ndarray:
    """Tileable smooth noise in [0, 1] with about ``cells`` blobs across."""
    g = rng.random((cells, cells)).astype(np.float32)
    big = np.tile(g, (3, 3))
    up = cv2.resize(big, (3 * size, 3 * size), interpolation=cv2.INTER_CUBIC)
    out = up[size : 2 * size, size : 2 * size]
    lo, hi = float(out.min()), float(out.max())
    return (out - lo) / max(hi - lo, 1e-6)


def _fractal(
    rng: np.random.Generator, cells: tuple[int, ...], weights: tuple[float, ...]
) -> np.ndarray:
    acc = sum(w * _noise(rng, c) for c, w in zip(cells, weights, strict=True))
    return acc / sum(weights)


def _grey(v: np.ndarray, lo: float, hi: float) -> np.ndarray:
    g = lo + (hi - lo) * v
    return np.repeat(g[:, :, None], 3, axis=2)


def _colorize(v: np.ndarray, palette: list[tuple[float, float, float]]) -> np.ndarray:
    """Map ``v`` in [0, 1] through a piecewise-linear RGB palette."""
    pal = np.array(palette, dtype=np.float32)
    x = np.clip(v, 0.0, 1.0) * (len(pal) - 1)
    i = np.minimum(x.astype(int), len(pal) - 2)
    t = (x - i)[..., None]
    return pal[i] * (1 - t) + pal[i + 1] * t


def _surface(rng: np.random.Generator, fam: Surface, variant: int) -> np.ndarray:
    n = _SIZE
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float32) / n
    if fam is Surface.FOLIAGE:
        v = _fractal(rng, (6 + 2 * variant, 16, 40), (0.5, 0.35, 0.25))
        return _grey(v**1.3, 0.35, 1.0)
    if fam is Surface.BARK:
        streak = _noise(rng, 24)[:, :1].repeat(n, axis=1).T  # vertical grain
        v = 0.6 * streak + 0.4 * _noise(rng, 20)
        return _grey(v, 0.45, 1.0)
    if fam is Surface.CONCRETE:
        v = _fractal(rng, (4, 16, 48), (0.3, 0.3, 0.4))
        return _grey(v, 0.72, 1.0)
    if fam is Surface.BRICK:
        rows = 8
        row = np.floor(yy * rows)
        off = (row % 2) * 0.5 / 4
        mortar = (np.abs(((yy * rows) % 1.0) - 0.5) > 0.42) | (
            np.abs(((xx + off) * 4 % 1.0) - 0.5) > 0.46
        )
        v = 0.8 + 0.2 * _noise(rng, 12)
        g = np.where(mortar, 1.0, v * (0.75 + 0.1 * variant))
        return np.repeat(g[:, :, None], 3, axis=2)
    if fam is Surface.CORRUGATED:
        ribs = 6 + 2 * variant
        v = 0.5 + 0.5 * np.sin(2 * np.pi * xx * ribs)
        rust = _noise(rng, 10) > 0.78
        g = 0.7 + 0.3 * v
        return np.repeat(np.where(rust, g * 0.7, g)[:, :, None], 3, axis=2)
    if fam is Surface.METAL:
        return _grey(_fractal(rng, (3, 24), (0.5, 0.5)), 0.8, 1.0)
    if fam is Surface.WOOD:
        planks = 4
        grain = _noise(rng, 32)[:1, :].repeat(n, axis=0)
        seams = (np.abs(((yy * planks) % 1.0) - 0.5) > 0.47).astype(np.float32)
        return _grey((0.7 + 0.3 * grain) * (1 - 0.4 * seams), 0.55, 1.0)
    if fam in (Surface.FABRIC, Surface.SKIN, Surface.PLASTIC, Surface.PAINT):
        return _grey(_noise(rng, 24), 0.85, 1.0)
    if fam is Surface.ROCK:
        return _grey(_fractal(rng, (5, 14, 40), (0.4, 0.35, 0.25)), 0.55, 1.0)
    if fam is Surface.HIVIS:
        base = np.array([(1.0, 0.55, 0.05), (0.85, 1.0, 0.1), (1.0, 0.35, 0.1)][variant])
        band = np.abs(yy - 0.55) < 0.05
        img = np.where(band[..., None], np.array([0.85, 0.85, 0.8]), base)
        return img * (0.9 + 0.1 * _noise(rng, 16)[..., None])
    if fam is Surface.CAMO:
        palettes = [
            [(0.22, 0.27, 0.14), (0.36, 0.40, 0.22), (0.42, 0.33, 0.2), (0.12, 0.12, 0.08)],
            [(0.55, 0.48, 0.33), (0.45, 0.38, 0.25), (0.66, 0.6, 0.45), (0.3, 0.27, 0.2)],
            [(0.25, 0.3, 0.18), (0.5, 0.45, 0.3), (0.18, 0.2, 0.12), (0.38, 0.42, 0.28)],
        ]
        pal = palettes[variant]
        v = _fractal(rng, (5, 11), (0.6, 0.4))
        idx = np.clip((v * len(pal)).astype(int), 0, len(pal) - 1)
        return np.array(pal)[idx]
    raise AssertionError(fam)


def _ground(rng: np.random.Generator, g: Ground, variant: int) -> np.ndarray:
    shift = 0.04 * (variant - 1)
    if g is Ground.GRASS:
        v = _fractal(rng, (4, 16, 64), (0.35, 0.35, 0.3))
        pal = [(0.2, 0.33 + shift, 0.12), (0.3, 0.45 + shift, 0.17), (0.42, 0.52, 0.22)]
    elif g is Ground.DRY_GRASS:
        v = _fractal(rng, (4, 16, 64), (0.3, 0.35, 0.35))
        pal = [(0.45, 0.4, 0.22), (0.62 + shift, 0.55, 0.32), (0.72, 0.66, 0.42)]
    elif g is Ground.DIRT:
        v = _fractal(rng, (3, 12, 48), (0.4, 0.35, 0.25))
        pal = [(0.34, 0.28, 0.21), (0.45 + shift, 0.38, 0.29), (0.55, 0.48, 0.38)]
    elif g is Ground.GRAVEL:
        v = _fractal(rng, (6, 40, 64), (0.2, 0.4, 0.4))
        pal = [(0.38, 0.37, 0.35), (0.55 + shift, 0.54, 0.5), (0.7, 0.68, 0.64)]
    elif g is Ground.SAND:
        v = _fractal(rng, (3, 10, 48), (0.5, 0.3, 0.2))
        pal = [(0.58, 0.54, 0.44), (0.68 + shift, 0.63, 0.52), (0.76, 0.72, 0.6)]
    elif g is Ground.ASPHALT:
        v = _fractal(rng, (4, 32, 64), (0.2, 0.4, 0.4))
        pal = [(0.18, 0.18, 0.19), (0.28 + shift, 0.28, 0.29), (0.38, 0.38, 0.38)]
    elif g is Ground.MUD:
        v = _fractal(rng, (3, 9, 30), (0.5, 0.3, 0.2))
        pal = [(0.22, 0.18, 0.12), (0.33 + shift, 0.27, 0.19), (0.42, 0.36, 0.27)]
    else:
        v = _fractal(rng, (5, 20, 64), (0.3, 0.4, 0.3))
        pal = [(0.28, 0.22, 0.14), (0.4, 0.32 + shift, 0.2), (0.5, 0.43, 0.28)]
    return _colorize(v, pal)


def texture_bank() -> dict[TextureKey, np.ndarray]:
    """Every texture: ``(family, variant)`` → RGB ``uint8`` array ``(128, 128, 3)``."""
    rng = np.random.default_rng(_BANK_SEED)
    bank: dict[TextureKey, np.ndarray] = {}
    for fam in Surface:
        for k in range(VARIANTS):
            bank[(fam, k)] = _to_u8(_surface(rng, fam, k))
    for g in Ground:
        for k in range(VARIANTS):
            bank[(g, k)] = _to_u8(_ground(rng, g, k))
    return bank


def _to_u8(img: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8))


def write_bank(directory: Path) -> Iterator[tuple[TextureKey, Path]]:
    """Write the bank as PNG files under ``directory``; yield ``(key, path)``."""
    directory.mkdir(parents=True, exist_ok=True)
    for (fam, k), img in texture_bank().items():
        path = directory / f"{type(fam).__name__.lower()}_{fam.value}_{k}.png"
        if not cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
            raise OSError(f"cannot write texture {path}")
        yield (fam, k), path
