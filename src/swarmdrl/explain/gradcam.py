"""Grad-CAM (Selvaraju et al.) of a chosen action's Q-value on a conv layer, through
Captum's ``LayerGradCam``, and overlays of heatmaps on camera frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from captum.attr import LayerAttribution, LayerGradCam
from torch import nn

from swarmdrl.io import atomic_write, pyplot


class ImagePolicy(nn.Module):
    """A policy that also needs a sensor vector, seen as image -> Q ``[B, A]`` with the
    vector held fixed (what Grad-CAM and occlusion maps expect)."""

    def __init__(self, net: nn.Module, vector: torch.Tensor):
        super().__init__()
        self.net, self.vector = net, vector

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.net(image, self.vector.expand(len(image), -1))


def gradcam(
    model: nn.Module, layer: nn.Module, images: torch.Tensor, actions: torch.Tensor | None = None
) -> np.ndarray:
    """Heatmaps ``[B, H, W]`` in [0, 1] of ``model``'s output for ``actions`` (int ``[B]``;
    default: each image's highest output, the greedy action) on ``layer``'s activations,
    upsampled to the image size. ``images``: ``[B, C, H, W]``, uint8 or float."""
    x = images.float() / 255.0 if images.dtype == torch.uint8 else images.float()
    if actions is None:
        with torch.no_grad():
            actions = model(x).argmax(-1)
    cam = LayerGradCam(model, layer).attribute(x, target=actions, relu_attributions=True)
    cam = LayerAttribution.interpolate(cam, tuple(x.shape[-2:]), "bilinear")[:, 0]
    peak = cam.flatten(1).max(1).values.clamp_min(1e-12)[:, None, None]
    return (cam / peak).detach().numpy()


def overlay(frame: np.ndarray, heat: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    """``frame`` (uint8 ``[H, W, 3]``) blended with ``heat`` (``[H, W]`` in [0, 1]) in the
    jet colour map; uint8 ``[H, W, 3]``."""
    import matplotlib  # slow to import: on use (see io.pyplot)

    colours = matplotlib.colormaps["jet"](np.clip(heat, 0, 1))[..., :3]
    mixed = (1 - alpha) * frame / 255.0 + alpha * colours
    return (mixed.clip(0, 1) * 255).astype(np.uint8)


def save_gallery(
    frames: list[np.ndarray],
    heats: list[np.ndarray],
    path: str | Path,
    titles: list[str] | None = None,
) -> Path:
    """A figure of frames (top row) above their Grad-CAM overlays (bottom row) with a
    colour bar, saved as PNG."""
    plt = pyplot()

    n = len(frames)
    fig, axes = plt.subplots(2, n, figsize=(2.2 * n + 0.8, 4.6), squeeze=False)
    for i in range(n):
        axes[0, i].imshow(frames[i])
        axes[1, i].imshow(overlay(frames[i], heats[i]))
        if titles:
            axes[0, i].set_title(titles[i], fontsize=8)
        for ax in axes[:, i]:
            ax.set_xticks([])
            ax.set_yticks([])
    axes[0, 0].set_ylabel("camera")
    axes[1, 0].set_ylabel("Grad-CAM")
    sm = plt.cm.ScalarMappable(cmap="jet", norm=plt.Normalize(0, 1))
    fig.colorbar(sm, ax=axes[1, :].tolist(), fraction=0.02, label="importance")
    path = Path(path)
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"))
    plt.close(fig)
    return path
