"""NOCS values <-> the head's outputs: bins per axis (classification) or raw values (regression).

Bins split [0, 1] into ``B`` equal intervals; bin ``k`` covers [k/B, (k+1)/B). Decoding takes the
bin's centre (k + 0.5)/B, so the round trip errs by at most 1/(2B) (1/64 for 32 bins). The 2019
code decodes to the lower edge k/B, a systematic -1/(2B) bias; that is not reproduced here.
"""

from __future__ import annotations

import torch

from .config import NOCS_DECODINGS, NOCS_MODES


def nocs_to_bins(nocs: torch.Tensor, num_bins: int) -> torch.Tensor:
    """Bin index (int64, same shape) of NOCS values; values outside [0, 1] go to the end bins."""
    return torch.clamp(torch.floor(nocs * num_bins), 0, num_bins - 1).to(torch.int64)


def bin_centres(num_bins: int, *, device=None, dtype=torch.float32) -> torch.Tensor:
    """(B,) centre of each bin: (k + 0.5) / B."""
    return (torch.arange(num_bins, device=device, dtype=dtype) + 0.5) / num_bins


def decode_nocs(head_output: torch.Tensor, *, mode: str = "bins", decoding: str = "bin_centre") -> torch.Tensor:
    """NOCS values from the head's class-selected output.

    Args:
        head_output: (N, 3, K, M, M): bin logits (K = B) in ``bins`` mode, raw values (K = 1) in
            ``regression`` mode.
        mode: ``bins`` or ``regression``.
        decoding: ``bin_centre`` (the argmax bin's centre) or ``expectation`` (the bin centres
            weighted by the softmax); ignored in ``regression`` mode.

    Returns:
        (N, 3, M, M) NOCS values in [0, 1].
    """
    if mode not in NOCS_MODES:
        raise ValueError(f"unknown NOCS mode {mode!r} (choose from {NOCS_MODES})")
    if mode == "regression":
        return head_output[:, :, 0].clamp(0.0, 1.0)
    if decoding not in NOCS_DECODINGS:
        raise ValueError(f"unknown NOCS decoding {decoding!r} (choose from {NOCS_DECODINGS})")
    num_bins = head_output.shape[2]
    centres = bin_centres(num_bins, device=head_output.device, dtype=head_output.dtype)
    if decoding == "bin_centre":
        # max(...).indices over the strided bin axis is several times faster than argmax on a CPU
        # (the same indices, ties included: the first maximum)
        return centres[head_output.max(dim=2).indices]
    probs = head_output.softmax(dim=2)
    return torch.einsum("nakxy,k->naxy", probs, centres)
