"""Deconvnet reconstruction snapshots: a camera frame beside what the decoder rebuilds
from the conv features (thesis Figs. 5.7-5.10)."""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from swarmdrl.io import atomic_write, pyplot


class Reconstructor(Protocol):
    """A network with a decoder (:class:`~swarmdrl.algos.dqn.CameraQNet`)."""

    def reconstruct(self, image: torch.Tensor) -> torch.Tensor: ...


@torch.no_grad()
def reconstruct(net: Reconstructor, images: np.ndarray) -> np.ndarray:
    """``net.reconstruct`` of uint8 images ``[B, C, H, W]`` as uint8, same shape."""
    rec = net.reconstruct(torch.as_tensor(images))
    return (rec.clamp(0, 1) * 255).round().to(torch.uint8).numpy()


def save_snapshot(
    net: Reconstructor,
    images: np.ndarray,
    path: str | Path,
    current_frame: slice,
    title: str = "",
) -> Path:
    """PNG of the current frames (channels ``current_frame`` of ``images [B, C, H, W]``:
    the environment's ``current_frame``) above their reconstructions."""
    plt = pyplot()

    rec = reconstruct(net, images)
    n = len(images)
    fig, axes = plt.subplots(2, n, figsize=(2.2 * n, 4.6), squeeze=False)
    for i in range(n):
        axes[0, i].imshow(images[i, current_frame].transpose(1, 2, 0))
        axes[1, i].imshow(rec[i, current_frame].transpose(1, 2, 0))
        for ax in axes[:, i]:
            ax.set_xticks([])
            ax.set_yticks([])
    axes[0, 0].set_ylabel("input")
    axes[1, 0].set_ylabel("reconstruction")
    if title:
        fig.suptitle(title, fontsize=9)
    path = Path(path)
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"))
    plt.close(fig)
    return path
