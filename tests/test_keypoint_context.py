"""Keypoint tokens as attention context (XFormerConfig.keypoint_context): the attention equals
its written-out formula, and the keypoint tokens reach the output exactly when a layer reads them."""
import math

import pytest
import torch

from train.model import XFormer, keypoint_only, small, synthetic_body_assets
from train.model.attention import SelfAttentionLayer
from train.tasks.hierarchy_cache import build_mesh_hierarchy

torch.set_num_threads(1)


def written_out(layer, x, kv):
    """post-norm layer: LN(x + MHA(x, kv)), then LN(. + FFN(.)), with the heads spelled out."""
    a = layer.attn
    h, d = a.num_heads, x.shape[-1]

    def heads(t):
        return t.reshape(t.shape[0], t.shape[1], h, d // h).transpose(1, 2)

    q, k, v = heads(a.q_proj(x)), heads(a.k_proj(kv)), heads(a.v_proj(kv))
    w = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(d // h), dim=-1)
    o = a.out_proj((w @ v).transpose(1, 2).reshape(x.shape))
    y = layer.norm1(x + o)
    return layer.norm2(y + layer.ffn(y))


@pytest.mark.parametrize("context_only", [False, True])
def test_attention_with_context_matches_formula(context_only):
    torch.manual_seed(0)
    layer = SelfAttentionLayer(32, 4, 64).eval()
    x, c = torch.randn(3, 7, 32), torch.randn(3, 5, 32)
    kv = c if context_only else torch.cat([x, c], dim=1)
    torch.testing.assert_close(layer(x, c, context_only), written_out(layer, x, kv), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(layer(x), written_out(layer, x, x), atol=1e-5, rtol=1e-5)


@pytest.fixture(scope="module")
def parts():
    assets = synthetic_body_assets(642)
    return assets, build_mesh_hierarchy(assets.template_vertices, assets.faces, cache=False)


def joints_after_perturbing_keypoint_tokens(parts, **overrides):
    """|change of the joints| when only the keypoint-token projection changes."""
    assets, hier = parts
    cfg = keypoint_only(small(), mesh_sizes=(160, 40), d_model=32, gcn_hidden=16, gcn_blocks=1, **overrides)
    torch.manual_seed(0)
    m = XFormer(cfg, assets, hier).eval()
    kp = torch.rand(2, assets.num_keypoints, 2) - 0.5
    with torch.no_grad():
        before = m(keypoints=kp).joints
        m.keypoint_branch.keypoint_proj.weight.add_(0.5)
        after = m(keypoints=kp).joints
    return float((after - before).abs().max())


@pytest.mark.parametrize("context", ["tokens", "keys", "only"])
def test_keypoint_tokens_reach_output_through_attention_only(parts, context):
    assert joints_after_perturbing_keypoint_tokens(parts, keypoint_context=context, n_back=0) == 0.0
    assert joints_after_perturbing_keypoint_tokens(parts, keypoint_context=context, n_back=1) > 1e-4


def test_unknown_keypoint_context_is_refused():
    with pytest.raises(ValueError, match="keypoint_context"):
        small(keypoint_context="queries")
