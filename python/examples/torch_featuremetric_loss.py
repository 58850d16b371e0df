"""badet's featuremetric OBA loss (paper Eq. 12) as a ``torch.autograd.Function``:
``badet.learned.FeaturemetricObaLoss``.

The loss of one frame pair is ``-sum_i log softmax(C[i, :])[target[i]]`` over the rows with a
ground-truth partner (``target[i] >= 0``); badet computes it and its gradient dL/dC in C++ over
numpy arrays, and the Function hands that gradient to autograd, so a network producing the
correspondence logits C (paper Eq. 5, the inner products of its RoI features) trains through it
(``train_roi_features.py`` does)::

    logits = feats_t @ feats_t2.T / temperature      # (HW, HW') torch tensor with grad
    target = badet.features.ground_truth_correspondences(box_t, H, W, box_t2, H, W, K,
                                                         T_cam_obj_t, T_cam_obj_t2, depth_t)
    loss = FeaturemetricObaLoss.apply(logits, torch.from_numpy(target))
    loss.backward()

Run this file to check the loss and its gradient against torch's own log-softmax (needs torch).
"""

import numpy as np

try:
    import torch
    from badet.learned import FeaturemetricObaLoss
except ImportError:  # torch is optional
    torch = None


def main():
    if torch is None:
        print("torch is not installed: nothing to run")
        return 0
    rng = np.random.default_rng(0)
    logits = torch.tensor(rng.normal(size=(12, 15)), requires_grad=True)
    target = torch.tensor(rng.integers(-1, 15, size=12))
    loss = FeaturemetricObaLoss.apply(logits, target)
    loss.backward()
    ref_logits = logits.detach().clone().requires_grad_(True)
    valid = target >= 0
    ref = -torch.log_softmax(ref_logits, dim=1)[valid, target[valid]].sum()
    ref.backward()
    ok = torch.allclose(loss, ref) and torch.allclose(logits.grad, ref_logits.grad)
    print(f"loss {loss.item():.6f} (torch {ref.item():.6f}); gradients agree: {ok}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
