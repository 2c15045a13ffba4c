"""torchvision's ``ColorJitter`` on uint8 RGB arrays, the way its PIL path computes it.

monodepth2 augments with ``transforms.ColorJitter.get_params(brightness, contrast, saturation,
hue)`` and applies the returned function to PIL images: brightness, contrast and saturation are
PIL ``ImageEnhance`` blends on uint8 (clipped), hue is a shift of the 8-bit H channel of PIL's HSV
mode. The same operations are done here with OpenCV on uint8 arrays (several times faster than
PIL and no PIL round trip); OpenCV's ``HSV_FULL`` uses the same 0..255 hue range as PIL. Results
agree with torchvision's PIL path to within one grey level for brightness, contrast and
saturation (OpenCV rounds where PIL truncates) and a few levels for hue (the two 8-bit HSV
conversions round differently); tests/adapters/test_color_jitter.py measures it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

BRIGHTNESS = (0.8, 1.2)
CONTRAST = (0.8, 1.2)
SATURATION = (0.8, 1.2)
HUE = (-0.1, 0.1)
"""monodepth2's jitter ranges (``MonoDataset.__init__``)."""


@dataclass(frozen=True)
class Jitter:
    """One draw of colour-jitter parameters, applied alike to every image of a sample.

    Attributes:
        order: permutation of (0 brightness, 1 contrast, 2 saturation, 3 hue), as torchvision.
        brightness, contrast, saturation: blend factors (1 = unchanged).
        hue: shift of the hue in turns, in [-0.5, 0.5] (0 = unchanged).
    """

    order: tuple[int, ...]
    brightness: float
    contrast: float
    saturation: float
    hue: float

    @classmethod
    def draw(cls, rng: np.random.Generator) -> "Jitter":
        """Draw parameters uniformly from monodepth2's ranges in a random order."""
        return cls(tuple(int(i) for i in rng.permutation(4)), float(rng.uniform(*BRIGHTNESS)),
                   float(rng.uniform(*CONTRAST)), float(rng.uniform(*SATURATION)),
                   float(rng.uniform(*HUE)))

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """Jitter one image.

        Args:
            image: RGB, shape (H, W, 3), uint8.

        Returns:
            The jittered image, shape (H, W, 3), uint8 (a new array).
        """
        out = image
        for op in self.order:
            if op == 0:
                out = _blend_constant(out, 0, self.brightness)
            elif op == 1:
                mean = float(cv2.cvtColor(out, cv2.COLOR_RGB2GRAY).mean())
                out = _blend_constant(out, int(mean + 0.5), self.contrast)
            elif op == 2:
                gray = cv2.cvtColor(cv2.cvtColor(out, cv2.COLOR_RGB2GRAY), cv2.COLOR_GRAY2RGB)
                out = _blend(out, gray, self.saturation)
            elif self.hue != 0.0:  # the 8-bit HSV round trip alone is lossy
                out = _shift_hue(out, self.hue)
        return out if out is not image else image.copy()


def _blend_constant(image: np.ndarray, value: int, factor: float) -> np.ndarray:
    """:func:`_blend` with a constant degenerate image ``value``, without making that image:
    ``cv2.addWeighted`` of the image with itself at weight 0 and the constant's share as
    ``gamma``, computed in float32 as ``addWeighted`` computes ``value * (1 - factor)``, so the
    output is the same, value for value (tests/adapters/test_color_jitter.py checks every grey
    level)."""
    share = float(np.float32(value) * np.float32(1.0 - factor))
    return cv2.addWeighted(image, factor, image, 0.0, share)


def _blend(image: np.ndarray, degenerate: np.ndarray, factor: float) -> np.ndarray:
    """PIL ``ImageEnhance``: ``degenerate + factor * (image - degenerate)``, clipped to uint8."""
    return cv2.addWeighted(image, factor, degenerate, 1.0 - factor, 0.0)


def _shift_hue(image: np.ndarray, hue: float) -> np.ndarray:
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV_FULL)
    shift = np.uint8(int(hue * 255) % 256)
    hsv[..., 0] += shift  # uint8 arithmetic wraps around, as PIL's hue channel does
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB_FULL)
