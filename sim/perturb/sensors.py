"""Sensor perturbations: the camera's exposure, gamma, noise and blur; the wheel encoders' errors."""
from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from nav.types import Frame
from sim.perturb.base import Perturbation, _number, _require, register

# --- camera ---------------------------------------------------------------------------------------

@register("camera")
@dataclass(frozen=True)
class CameraEffects(Perturbation):
    """What a real camera adds to the rendered image, in this order: horizontal motion blur, exposure
    gain, gamma, Gaussian noise, rounding to uint8. Depth is left alone."""

    exposure: float = 1.0
    """Multiplicative gain on intensity (1 = as rendered; 0.5 = one stop under)."""
    gamma: float = 1.0
    """Exponent on normalised intensity: out = in ** gamma (> 1 darkens mid-tones, < 1 lifts them)."""
    noise_std: float = 0.0
    """Standard deviation of additive Gaussian noise per pixel and channel (0-255 units)."""
    blur_px: int = 0
    """Length (px) of the horizontal box kernel of motion blur (0 or 1 = none)."""

    def __post_init__(self) -> None:
        _require(_number(self.exposure) and 0.0 < self.exposure <= 100.0, self, "exposure", self.exposure,
                 "must be a gain in (0, 100]")
        _require(_number(self.gamma) and 0.05 <= self.gamma <= 20.0, self, "gamma", self.gamma, "must be in [0.05, 20]")
        _require(_number(self.noise_std) and 0.0 <= self.noise_std <= 255.0, self, "noise_std", self.noise_std,
                 "must be in [0, 255] (0-255 intensity units)")
        _require(isinstance(self.blur_px, (int, np.integer)) and not isinstance(self.blur_px, bool)
                 and 0 <= self.blur_px <= 200, self, "blur_px", self.blur_px,
                 "must be an integer kernel length in [0, 200] px")

    def apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The effects on an HxWx3 uint8 image (noise drawn from `rng`)."""
        img = image.astype(np.float32)
        if self.blur_px > 1:
            img = cv2.blur(img, (int(self.blur_px), 1), borderType=cv2.BORDER_REFLECT)
        if self.exposure != 1.0:
            img *= self.exposure
        if self.gamma != 1.0:
            img = 255.0 * np.clip(img / 255.0, 0.0, 1.0) ** self.gamma
        if self.noise_std > 0:
            img += rng.normal(0.0, self.noise_std, img.shape).astype(np.float32)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)

    def on_observe(self, frame: Frame, rng: np.random.Generator) -> Frame:
        return replace(frame, image=self.apply(frame.image, rng))


# --- odometry -------------------------------------------------------------------------------------

@register("odometry")
@dataclass(frozen=True)
class OdometryError(Perturbation):
    """Wheel-encoder errors for the episode: replaces the world's `OdometryConfig` at reset."""

    scale_left: float = 0.0
    """Scale error of the left wheel's travel (fraction: 0.02 reads 2 % long)."""
    scale_right: float = 0.0
    """Scale error of the right wheel's travel (fraction)."""
    noise: float = 0.0
    """White noise on each wheel's travel (m per sqrt(m) travelled)."""
    slip: float = 0.0
    """Slip: fraction of travel lost, drawn per step in [0, slip]."""

    def __post_init__(self) -> None:
        for f in ("scale_left", "scale_right"):
            v = getattr(self, f)
            _require(_number(v) and -0.5 <= v <= 0.5, self, f, v, "must be a fraction in [-0.5, 0.5]")
        _require(_number(self.noise) and 0.0 <= self.noise <= 1.0, self, "noise", self.noise,
                 "must be in [0, 1] m/sqrt(m)")
        _require(_number(self.slip) and 0.0 <= self.slip < 1.0, self, "slip", self.slip, "must be a fraction in [0, 1)")

    def on_reset(self, world, rng) -> None:
        world.odometry.config = replace(world.odometry.config, scale_left=self.scale_left,
                                        scale_right=self.scale_right, noise=self.noise, slip=self.slip)


