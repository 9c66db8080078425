"""Grad-CAM, occlusion and reconstruction tools on small hand-built CNNs."""

import numpy as np
import pytest
import torch
from torch import nn

from swarmdrl.algos.dqn import CameraQNet, DQNConfig
from swarmdrl.envs import make
from swarmdrl.explain.gradcam import ImagePolicy, gradcam, save_gallery
from swarmdrl.explain.occlusion import GREY, PLACES, Occluded, occlude, occlusion_map, square
from swarmdrl.explain.reconstruction import save_snapshot


class LeftHalfNet(nn.Module):
    """Q depends only on the left half of the image (the right half is blanked)."""

    def __init__(self):
        super().__init__()
        torch.manual_seed(0)
        self.conv = nn.Conv2d(3, 4, 3, padding=1, bias=False)
        self.head = nn.Linear(4, 2)

    def forward(self, x):
        mask = torch.zeros_like(x)
        mask[..., : x.shape[-1] // 2] = 1.0
        return self.head(torch.relu(self.conv(x * mask)).mean((-2, -1)))


def test_gradcam_highlights_the_half_the_q_value_depends_on():
    net = LeftHalfNet()
    images = torch.rand(4, 3, 16, 16)
    heat = gradcam(net, net.conv, images, actions=torch.zeros(4, dtype=torch.long))
    assert heat.shape == (4, 16, 16)
    left, right = heat[..., :8].mean(), heat[..., 9:].mean()  # column 8: the conv's reach
    assert left > 0.01 and right < 0.05 * left


def test_occlusion_puts_the_square_where_named():
    for place, (r, c) in zip(PLACES, [(32, 32), (0, 0), (0, 64), (64, 0), (64, 64)], strict=True):
        img = np.zeros((2, 6, 128, 128), np.uint8)
        occlude(img, place, 64)
        grey = np.argwhere(img[0, 0] == GREY)
        assert grey.min(0).tolist() == [r, c] and grey.max(0).tolist() == [r + 63, c + 63]
        assert (img[:, :, r : r + 64, c : c + 64] == GREY).all()  # all robots, both frames
    with pytest.raises(ValueError, match="place.*centre"):
        square("middle", 128, 64)


def test_the_occlusion_wrapper_covers_every_robots_camera():
    env = Occluded(make("roundtrip", num_envs=2, seed=0, image_size=32, num_agents=4), "centre")
    obs, _ = env.reset(seed=0)
    assert (obs["image"][..., 8:24, 8:24] == GREY).all()
    obs, *_ = env.step(env.sample_actions(np.random.default_rng(0)))
    assert (obs["image"][..., 8:24, 8:24] == GREY).all()
    assert not (obs["image"][..., :8, :] == GREY).all()
    # a partial reset and a scene set by hand are covered too
    assert (env.reset_envs(np.array([1]))["image"][..., 8:24, 8:24] == GREY).all()
    xy = [[-3.0 + k, 0.0] for k in range(4)]
    assert (env.place(0, xy, 0.0, [0, 1, 0, 1])["image"][..., 8:24, 8:24] == GREY).all()


def test_the_occlusion_map_marks_what_the_output_depends_on():
    net = LeftHalfNet()
    image = torch.rand(3, 16, 16)
    drop = np.abs(occlusion_map(net, image, side=4, stride=4, action=0))
    assert drop[:, 8:].max() == 0.0 and drop[:, :8].max() > 0.0


def test_snapshots_and_galleries_are_written(tmp_path):
    net = CameraQNet((6, 32, 32), 12, 6, DQNConfig())
    images = np.random.default_rng(0).integers(0, 256, (3, 6, 32, 32), dtype=np.uint8)
    assert save_snapshot(net, images, tmp_path / "rec.png", slice(3, 6)).stat().st_size > 0
    heat = gradcam(ImagePolicy(net, torch.zeros(1, 12)), net.last_conv, torch.as_tensor(images))
    frames = [im[3:6].transpose(1, 2, 0) for im in images]
    assert save_gallery(frames, list(heat), tmp_path / "cam.png").stat().st_size > 0
