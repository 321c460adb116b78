"""Headless Chromium screenshots and a colour checker for the viewer's pages."""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
    "--hide-scrollbars",
)
WIDTH, HEIGHT = 800, 600


def chromium() -> str:
    """Path of the chromium binary; skip (locally) or fail (in CI) when it is absent."""
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found:
        return found
    if os.environ.get("CI"):
        pytest.fail("chromium is missing in CI (.ci/run installs Debian's chromium)")
    pytest.skip("chromium not installed (apt-get install chromium); browser tests skipped")


def screenshot(url: str, out: Path, budget_ms: int = 5000, timeout: float = 40.0) -> np.ndarray:
    """Render ``url`` headless at 800x600 and return the screenshot as (H, W, 3) uint8."""
    from PIL import Image

    binary = chromium()
    with tempfile.TemporaryDirectory(prefix="wbqp-chromium-") as profile:
        subprocess.run(
            [
                binary,
                *CHROMIUM_FLAGS,
                f"--user-data-dir={profile}",
                f"--window-size={WIDTH},{HEIGHT}",
                f"--virtual-time-budget={budget_ms}",
                f"--screenshot={out}",
                url,
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            timeout=timeout,
            check=False,
        )
    assert out.is_file(), f"chromium wrote no screenshot of {url}"
    return np.asarray(Image.open(out).convert("RGB"))


def _hsv(image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hue (deg), saturation and value of every pixel (vectorised ``colorsys.rgb_to_hsv``)."""
    rgb = image.astype(float) / 255.0
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    val = rgb.max(axis=-1)
    delta = val - rgb.min(axis=-1)
    sat = np.where(val > 0, delta / np.where(val > 0, val, 1.0), 0.0)
    safe = np.where(delta > 0, delta, 1.0)
    hue = np.where(
        val == r,
        (g - b) / safe % 6.0,
        np.where(val == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0),
    )
    return np.where(delta > 0, hue * 60.0, 0.0), sat, val


def colour_masks(image: np.ndarray) -> dict[str, np.ndarray]:
    """Pixels of gripper A (steel blue), gripper B (orange) and the object (sea green)."""
    hue, sat, val = _hsv(image)
    return {
        "gripper A (steel blue)": (hue > 195) & (hue < 225) & (sat > 0.35) & (val > 0.25),
        "gripper B (orange)": (hue > 20) & (hue < 42) & (sat > 0.6) & (val > 0.5),
        "object (sea green)": (hue > 130) & (hue < 160) & (sat > 0.3) & (val > 0.25),
    }


def scene_problems(image: np.ndarray, min_pixels: int = 150) -> list[str]:
    """What is wrong with a screenshot of the exchange seen from above (empty: all good).

    Expects gripper A left of centre, gripper B right of centre, the object in the centre.
    """
    if float(image.astype(float).std()) < 3.0:
        return ["blank page"]
    h, w = image.shape[:2]
    masks = colour_masks(image)
    regions = {
        "gripper A (steel blue)": (slice(0, h), slice(0, w // 2)),
        "gripper B (orange)": (slice(0, h), slice(w // 2, w)),
        "object (sea green)": (
            slice(int(0.35 * h), int(0.65 * h)),
            slice(int(0.35 * w), int(0.65 * w)),
        ),
    }
    problems = []
    for name, (rows, cols) in regions.items():
        count = int(masks[name][rows, cols].sum())
        if count < min_pixels:
            problems.append(f"missing {name}: {count} pixels in its region")
    return problems


def alex_scene_problems(image: np.ndarray, min_pixels: int = 400) -> list[str]:
    """What is wrong with a screenshot of Alex holding the object (empty: all good).

    Expects Alex's left arm and hand (steel blue), its right ones (orange) and the object
    (sea green) somewhere in the 3/4 view.
    """
    if float(image.astype(float).std()) < 3.0:
        return ["blank page"]
    masks = colour_masks(image)
    names = {
        "gripper A (steel blue)": "left arm (steel blue)",
        "gripper B (orange)": "right arm (orange)",
        "object (sea green)": "object (sea green)",
    }
    problems = []
    for key, name in names.items():
        count = int(masks[key].sum())
        if count < min_pixels:
            problems.append(f"missing {name}: {count} pixels")
    return problems
