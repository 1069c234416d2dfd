"""The augmentation recipe and its batched transforms: ``augment_views`` / ``augmented_view`` turn a chunk of frames
into random views (``lcla-augment`` writes them as extra cameras; ``lcla-browse`` shows them on the fly).

The views follow the paper ("random combinations of cropping, colour jitter, contrast and sharpness
changes, blurring, perspective distortion, noise injection, and random erasing"); each step is
applied with its own probability and its own random parameters per frame, so every view of every
frame is a different random combination. They are computed on whole chunks of frames as batched
tensor operations: the crop and the perspective distortion are one ``grid_sample``, brightness, saturation, hue
and contrast one affine colour map per frame, sharpness and blur grouped convolutions on the frames that draw
them. A view is reproducible for its (seed, view).
"""

from __future__ import annotations

import math

import numpy as np

# The recipe (probability, range); torchvision v2's defaults where the paper names a transform.
CROP_SCALE, CROP_RATIO = (0.6, 1.0), (0.85, 1.18)  # RandomResizedCrop: area fraction, aspect ratio
JITTER_P, BRIGHTNESS, SATURATION, HUE = 0.8, 0.4, 0.4, 0.05  # ColorJitter: factor 1 +- x, hue +- x turns
CONTRAST_P, CONTRAST = 0.5, 0.5
SHARPNESS_P, SHARPNESS = 0.3, 2.5  # adjust_sharpness factor
BLUR_P, BLUR_KERNEL, BLUR_SIGMA = 0.3, 5, (0.1, 1.5)
PERSPECTIVE_P, PERSPECTIVE = 0.3, 0.25  # RandomPerspective distortion_scale
PERSPECTIVE_LATTICE = 29  # points per side where the homography is evaluated exactly (every 8th pixel at 224)
NOISE_P, NOISE_SIGMA = 0.3, 0.04  # Gaussian noise on [0, 1] pixels
NOISE_SHIFT = 32  # a frame's noise is a window of the view's noise field, shifted by up to this many pixels
ERASE_P, ERASE_SCALE, ERASE_RATIO, ERASE_VALUE = 0.3, (0.02, 0.12), (0.3, 3.3), 0.5
RECIPE = {
    "crop": {"scale": CROP_SCALE, "ratio": CROP_RATIO},
    "colour_jitter": {"p": JITTER_P, "brightness": BRIGHTNESS, "saturation": SATURATION, "hue": HUE},
    "contrast": {"p": CONTRAST_P, "contrast": CONTRAST},
    "sharpness": {"p": SHARPNESS_P, "factor": SHARPNESS},
    "blur": {"p": BLUR_P, "kernel": BLUR_KERNEL, "sigma": BLUR_SIGMA},
    "perspective": {"p": PERSPECTIVE_P, "distortion": PERSPECTIVE},
    "noise": {"p": NOISE_P, "sigma": NOISE_SIGMA, "shift": NOISE_SHIFT},
    "erasing": {"p": ERASE_P, "scale": ERASE_SCALE, "ratio": ERASE_RATIO, "value": ERASE_VALUE},
}
CHUNK_FRAMES = 32  # frames per batched transform call (memory: ~40 MB of float32 at 224x224)
LUMA = (0.2989, 0.587, 0.114)  # torchvision's rgb_to_grayscale weights
_RGB_TO_YIQ = ((0.299, 0.587, 0.114), (0.596, -0.274, -0.322), (0.211, -0.523, 0.312))


def _generator(seed: int | list[int]):
    import torch

    g = torch.Generator()
    g.manual_seed(int(np.random.SeedSequence(seed).generate_state(1)[0]))
    return g


def _uniform(g, shape, lo: float, hi: float):
    import torch

    return lo + (hi - lo) * torch.rand(shape, generator=g, dtype=torch.float64)


def _sampling_grid(g, n: int, h: int, w: int):
    """``grid_sample`` grids (n, h, w, 2) of a random resized crop followed, on ``PERSPECTIVE_P`` of the
    frames, by a random perspective distortion (RandomResizedCrop's and RandomPerspective's parameter
    rules). Where the distortion looks beyond the crop it sees the source around it (torchvision fills
    black there); only beyond the source image is black."""
    import torch
    import torch.nn.functional as F

    area = _uniform(g, (n, 10), *CROP_SCALE) * h * w  # RandomResizedCrop: 10 tries, else the whole image
    aspect = torch.exp(_uniform(g, (n, 10), math.log(CROP_RATIO[0]), math.log(CROP_RATIO[1])))
    cw, ch = torch.sqrt(area * aspect).round(), torch.sqrt(area / aspect).round()
    fits = (cw <= w) & (ch <= h)
    first = fits.to(torch.int8).argmax(1, keepdim=True)
    cw = torch.where(fits.any(1), cw.gather(1, first)[:, 0], float(w))
    ch = torch.where(fits.any(1), ch.gather(1, first)[:, 0], float(h))
    top = torch.floor(torch.rand(n, generator=g, dtype=torch.float64) * (h - ch + 1))
    left = torch.floor(torch.rand(n, generator=g, dtype=torch.float64) * (w - cw + 1))
    distort = torch.rand(n, generator=g) < PERSPECTIVE_P  # corners move inwards by up to 25% of half the size
    offsets = torch.rand((n, 4, 2), generator=g, dtype=torch.float64) * torch.tensor(
        [PERSPECTIVE * (w // 2), PERSPECTIVE * (h // 2)], dtype=torch.float64
    )

    # The crop in grid_sample's [-1, 1] coordinates (align_corners=False): source = scale * output + shift,
    # separately in x and y, for an output pixel centre at (2 i + 1) / size - 1.
    scale = torch.stack([cw / w, ch / h], -1).float()[:, None, None, :]  # (n, 1, 1, 2)
    shift = torch.stack([(2 * left + cw) / w - 1, (2 * top + ch) / h - 1], -1).float()[:, None, None, :]
    gy, gx = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    size = torch.tensor([w, h], dtype=torch.float32)
    grid = torch.addcmul(shift, (2 * torch.stack([gx, gy], -1) + 1) / size - 1, scale)
    idx = distort.nonzero()[:, 0]
    if len(idx):
        k = len(idx)
        start = torch.tensor([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], dtype=torch.float64).expand(k, 4, 2)
        end = start + offsets[idx] * torch.tensor([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=torch.float64)
        # The homography taking an output pixel (an end point) to the distorted image's pixel (its start point).
        x, y, xs, ys = end[..., 0], end[..., 1], start[..., 0], start[..., 1]
        one, zero = torch.ones_like(x), torch.zeros_like(x)
        rows = torch.cat(
            [
                torch.stack([x, y, one, zero, zero, zero, -x * xs, -y * xs], -1),
                torch.stack([zero, zero, zero, x, y, one, -x * ys, -y * ys], -1),
            ],
            1,
        )
        c = torch.linalg.solve(rows, torch.cat([xs, ys], 1))[:, :, None, None]
        # Evaluated on a coarse lattice and interpolated (a mild homography is smooth: well under 0.1 px off).
        cy, cx = torch.meshgrid(
            torch.linspace(0, h - 1, PERSPECTIVE_LATTICE, dtype=torch.float64),
            torch.linspace(0, w - 1, PERSPECTIVE_LATTICE, dtype=torch.float64),
            indexing="ij",
        )
        den = c[:, 6] * cx + c[:, 7] * cy + 1
        px, py = (c[:, 0] * cx + c[:, 1] * cy + c[:, 2]) / den, (c[:, 3] * cx + c[:, 4] * cy + c[:, 5]) / den
        sc, sh = scale[idx, 0, 0].double(), shift[idx, 0, 0].double()
        coarse = torch.stack(
            [
                sc[:, 0, None, None] * ((2 * px + 1) / w - 1) + sh[:, 0, None, None],
                sc[:, 1, None, None] * ((2 * py + 1) / h - 1) + sh[:, 1, None, None],
            ],
            1,
        ).float()
        grid[idx] = F.interpolate(coarse, size=(h, w), mode="bilinear", align_corners=True).permute(0, 2, 3, 1)
    return grid


def _colour_maps(g, n: int):
    """Per frame a 3x3 colour matrix (brightness, saturation, then a hue rotation in YIQ space) and a
    contrast factor; identity where the frame did not draw the step."""
    import torch

    jitter = torch.rand(n, generator=g) < JITTER_P
    b = torch.where(jitter, _uniform(g, n, 1 - BRIGHTNESS, 1 + BRIGHTNESS), 1.0)
    s = torch.where(jitter, _uniform(g, n, 1 - SATURATION, 1 + SATURATION), 1.0)
    hue = torch.where(jitter, _uniform(g, n, -HUE, HUE), 0.0) * 2 * math.pi
    contrast = torch.rand(n, generator=g) < CONTRAST_P
    c = torch.where(contrast, _uniform(g, n, 1 - CONTRAST, 1 + CONTRAST), 1.0)
    luma = torch.tensor(LUMA, dtype=torch.float64)
    eye = torch.eye(3, dtype=torch.float64)
    saturation = s[:, None, None] * eye + (1 - s)[:, None, None] * torch.ones(3, 1, dtype=torch.float64) * luma
    yiq = torch.tensor(_RGB_TO_YIQ, dtype=torch.float64)
    rotation = eye.repeat(n, 1, 1)
    rotation[:, 1, 1], rotation[:, 1, 2], rotation[:, 2, 1], rotation[:, 2, 2] = (
        torch.cos(hue),
        -torch.sin(hue),
        torch.sin(hue),
        torch.cos(hue),
    )
    matrix = torch.linalg.inv(yiq) @ rotation @ yiq @ saturation * b[:, None, None]
    return matrix.to(torch.float32), c.to(torch.float32)


def _blur(x, sigma):
    """Gaussian blur (kernel ``BLUR_KERNEL``, reflect padding) of (b, 3, h, w) with a sigma per frame."""
    import torch
    import torch.nn.functional as F

    b, ch, h, w = x.shape
    t = torch.arange(BLUR_KERNEL, dtype=torch.float32) - BLUR_KERNEL // 2
    kernel = torch.exp(-(t**2) / (2 * sigma.float()[:, None] ** 2))
    kernel = (kernel / kernel.sum(1, keepdim=True)).repeat_interleave(ch, 0)  # (b * 3, k)
    pad = BLUR_KERNEL // 2
    flat = F.pad(x.reshape(1, b * ch, h, w), (pad, pad, pad, pad), mode="reflect")
    flat = F.conv2d(flat, kernel[:, None, None, :], groups=b * ch)
    flat = F.conv2d(flat, kernel[:, None, :, None], groups=b * ch)
    return flat.reshape(b, ch, h, w)


def _sharpen(x):
    """``adjust_sharpness(x, SHARPNESS)`` before its clamp: blend with the 3x3 smoothed copy (centre weight
    5 of 13), borders unchanged. The 3x3 box sum is four shifted adds."""
    inner = x[..., 1:-1, 1:-1]
    rows = x[..., :-2, :] + x[..., 1:-1, :] + x[..., 2:, :]
    box = rows[..., :-2] + rows[..., 1:-1] + rows[..., 2:]
    # SHARPNESS * inner + (1 - SHARPNESS) * (box + 4 * inner) / 13
    out = x.clone()
    out[..., 1:-1, 1:-1] = box.mul_((1 - SHARPNESS) / 13).add_(inner, alpha=SHARPNESS + 4 * (1 - SHARPNESS) / 13)
    return out


def _one_view(frames, g, channels_last: bool):
    """One random view of uint8 (n, 3, h, w) ``frames``, computed ``CHUNK_FRAMES`` at a time.

    Pixels stay in 0..255 plus 0.5 throughout (every later step is shift-invariant), so the final
    conversion to uint8, a truncation, rounds."""
    import torch
    import torch.nn.functional as F

    n, _, h, w = frames.shape
    grid = _sampling_grid(g, n, h, w)
    matrix, contrast = _colour_maps(g, n)
    flags = torch.rand((4, n), generator=g)
    sharpen, blur, noise, erase = (flags[0] < SHARPNESS_P, flags[1] < BLUR_P, flags[2] < NOISE_P, flags[3] < ERASE_P)
    sigma = _uniform(g, n, *BLUR_SIGMA)
    area = _uniform(g, n, *ERASE_SCALE) * h * w
    ratio = torch.exp(_uniform(g, n, math.log(ERASE_RATIO[0]), math.log(ERASE_RATIO[1])))
    eh = torch.sqrt(area * ratio).round().clamp(1, h - 1).long()
    ew = torch.sqrt(area / ratio).round().clamp(1, w - 1).long()
    et = (torch.rand(n, generator=g, dtype=torch.float64) * (h - eh + 1)).long().tolist()
    el = (torch.rand(n, generator=g, dtype=torch.float64) * (w - ew + 1)).long().tolist()
    eh, ew = eh.tolist(), ew.tolist()
    field = torch.randn((3, h + NOISE_SHIFT, w + NOISE_SHIFT), generator=g)  # Gaussian noise, one field per view
    ny, nx = torch.randint(0, NOISE_SHIFT + 1, (2, n), generator=g).tolist()
    luma = torch.tensor(LUMA)
    bounds = (0.5, 255.5)
    # contrast: c * M x + (1 - c) * mean grey level of M x, with mean(luma . M x) = luma . M mean(x)
    scaled = contrast[:, None, None] * matrix
    grey = (1 - contrast)[:, None] * (luma @ matrix)  # (n, 3): times the mean colour gives the grey level
    out = torch.empty((n, h, w, 3) if channels_last else (n, 3, h, w), dtype=torch.uint8)
    for a in range(0, n, CHUNK_FRAMES):
        z = slice(a, min(a + CHUNK_FRAMES, n))
        x = F.grid_sample(frames[z].float(), grid[z], mode="bilinear", padding_mode="zeros", align_corners=False)
        b = x.shape[0]
        x = x.reshape(b, 3, h * w)
        bias = (grey[z] * x.mean(-1)).sum(-1) + 0.5
        x = torch.baddbmm(bias[:, None, None].expand(b, 3, 1), scaled[z], x).reshape(b, 3, h, w)
        idx = sharpen[z].nonzero()[:, 0]
        if len(idx):
            x[idx] = _sharpen(x[idx].clamp_(*bounds))
        idx = blur[z].nonzero()[:, 0]
        if len(idx):
            x[idx] = _blur(x[idx], sigma[z][idx])
        for i in noise[z].nonzero()[:, 0].tolist():  # a window of the view's noise field, at a random offset
            x[i].add_(field[:, ny[a + i] : ny[a + i] + h, nx[a + i] : nx[a + i] + w], alpha=NOISE_SIGMA * 255)
        for i in erase[z].nonzero()[:, 0].tolist():
            k = a + i
            x[i, :, et[k] : et[k] + eh[k], el[k] : el[k] + ew[k]] = ERASE_VALUE * 255 + 0.5
        x.clamp_(*bounds)  # once, after every step (torchvision clamps after each; alike but at saturated pixels)
        out[z] = x.permute(0, 2, 3, 1) if channels_last else x  # the cast to uint8 truncates: rounds
    return out


def augmented_view(frames, seed: int | list[int], view: int, channels_last: bool = False):
    """View ``view`` of (n, 3, h, w) ``frames`` (uint8, or float 0-255), reproducible for (seed, view): uint8
    (n, 3, h, w), or (n, h, w, 3) with ``channels_last`` (what a video encoder takes)."""
    seed = [seed] if isinstance(seed, int) else list(seed)
    return _one_view(frames, _generator([*seed, view]), channels_last)


def augment_views(frames, num_views: int, seed: int | list[int]):
    """``frames`` uint8 (N, 3, H, W) tensor -> uint8 (N, num_views, 3, H, W), reproducible for ``seed``."""
    import torch

    return torch.stack([augmented_view(frames, seed, v) for v in range(num_views)], 1)
