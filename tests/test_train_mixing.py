"""Mixing: explicit weights, seed-reproducible, epoch length in samples, disjoint ranks, resumable."""
import numpy as np
import torch

from train.data.collate import collate
from train.data.memory import MemorySource, synthetic_keypoint_samples
from train.data.mixing import MixedDataset, MixturePlan, MixtureSampler, largest_remainder
from train.data.sample import make_sample


def _take(sampler, n):
    out = []
    for k in sampler:
        out.append(k)
        if len(out) == n:
            break
    return out


def test_proportions_follow_weights_not_sizes():
    plan = MixturePlan([10, 1000, 37], [0.5, 0.3, 0.2], epoch_samples=1000, seed=3)
    assert list(plan.counts) == [500, 300, 200]
    keys = _take(MixtureSampler(plan), 5000)
    frac = np.bincount([k[0] for k in keys], minlength=3) / len(keys)
    np.testing.assert_allclose(frac, [0.5, 0.3, 0.2], atol=0.01)
    # within any window of 200 samples the mix stays near the weights (shuffled, not blocked)
    w = np.bincount([k[0] for k in keys[1000:1200]], minlength=3) / 200
    np.testing.assert_allclose(w, [0.5, 0.3, 0.2], atol=0.1)
    assert list(largest_remainder([1, 1, 1], 10)) in ([4, 3, 3], [3, 4, 3], [3, 3, 4])


def test_small_source_cycles_through_permutations_large_one_never_repeats():
    plan = MixturePlan([10, 1000], [0.5, 0.5], epoch_samples=200, seed=0)
    keys = _take(MixtureSampler(plan), 400)
    small = [k[1] for k in keys if k[0] == 0]
    for i in range(0, 200, 10):  # every block of 10 draws is a permutation of the small source
        assert sorted(small[i:i + 10]) == list(range(10))
    large = [k[1] for k in keys if k[0] == 1]
    assert len(set(large)) == len(large) == 200


def test_reproducible_from_seed():
    a = _take(MixtureSampler(MixturePlan([50, 70], [1, 2], 90, seed=7)), 300)
    b = _take(MixtureSampler(MixturePlan([50, 70], [1, 2], 90, seed=7)), 300)
    c = _take(MixtureSampler(MixturePlan([50, 70], [1, 2], 90, seed=8)), 300)
    assert a == b and a != c


def test_ranks_are_disjoint_and_cover_the_stream():
    plan = MixturePlan([50, 70], [1, 2], 90, seed=1)
    single = _take(MixtureSampler(plan), 120)
    r0 = _take(MixtureSampler(plan, rank=0, world_size=3), 40)
    r1 = _take(MixtureSampler(plan, rank=1, world_size=3), 40)
    r2 = _take(MixtureSampler(plan, rank=2, world_size=3), 40)
    pos = [k[2] for k in r0 + r1 + r2]
    assert len(set(pos)) == 120 and sorted(pos) == list(range(120))
    assert sorted(r0 + r1 + r2) == sorted(single)


def test_resume_start_continues_the_same_stream():
    plan = MixturePlan([50, 70], [1, 2], 90, seed=1)
    full = _take(MixtureSampler(plan), 200)
    assert _take(MixtureSampler(plan, start=130), 70) == full[130:]


def test_augmentation_depends_on_position_not_on_workers():
    from train.config import AugmentConfig

    aug = AugmentConfig(shift_px=10, noise_px=2, dropout=0.1)
    ds = MixedDataset([MemorySource(synthetic_keypoint_samples(20), augment=aug)])
    plan = MixturePlan([20], [1], 20, seed=0)
    keys = _take(MixtureSampler(plan), 40)
    loader = lambda w: torch.utils.data.DataLoader(  # noqa: E731
        ds, batch_size=8, sampler=MixtureSampler(plan, num_samples=40), collate_fn=collate, num_workers=w)
    a = torch.cat([b["keypoints_2d"] for b in loader(0)])
    b = torch.cat([b["keypoints_2d"] for b in loader(2)])
    assert torch.equal(a, b)
    # the same sample index at two positions gets different augmentations
    assert not np.array_equal(ds[keys[0]]["keypoints_2d"], ds[(keys[0][0], keys[0][1], 999, 0)]["keypoints_2d"])


def test_collate_mixed_batch():
    k = 5
    kp = np.zeros((k, 3), np.float32)
    a = make_sample(kp, kp[:, :2], joints_3d=np.ones((24, 3)), vertices=np.ones((10, 3)))
    b = make_sample(kp, kp[:, :2], image=np.ones((3, 8, 8)))
    batch = collate([a, b])
    assert batch["image"].shape == (2, 3, 8, 8) and float(batch["image"][0].abs().sum()) == 0
    assert batch["joints_3d"].shape == (2, 24, 3) and float(batch["joints_3d"][1].abs().sum()) == 0
    assert batch["has_image"].tolist() == [0, 1] and batch["has_3d"].tolist() == [1, 0]
    assert batch["has_vertices"].tolist() == [1, 0]
