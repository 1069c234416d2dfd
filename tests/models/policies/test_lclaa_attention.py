"""LCLAA's two attentions run one code path in training and at inference, and that path is
nn.MultiheadAttention's function over the module's own parameters: values and gradients to float rounding."""

from __future__ import annotations

import pytest
import torch

from models.policies.lclaa.adapter import CrossAttentionBlock, LCLAAAdapter, PatchContext

BATCH_SIZES = (1, 3, 8)


def _values_and_grads(fn, inputs: list[torch.Tensor], module: torch.nn.Module) -> list[torch.Tensor]:
    """fn(*inputs), then the gradients of a fixed random projection of it w.r.t. the inputs and every parameter."""
    inputs = [x.detach().clone().requires_grad_(True) for x in inputs]
    module.zero_grad(set_to_none=True)
    out = fn(*inputs)
    cotangent = torch.randn(out.shape, generator=torch.Generator().manual_seed(7))
    (out * cotangent).sum().backward()
    return [out.detach(), *(x.grad for x in inputs), *(p.grad for p in module.parameters())]


def _assert_all_close(ours: list[torch.Tensor], reference: list[torch.Tensor]) -> None:
    assert len(ours) == len(reference)
    for a, b in zip(ours, reference, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("training", [True, False])
@pytest.mark.parametrize("batch", BATCH_SIZES)
def test_patch_self_attention_is_multihead_attention_in_training_and_at_inference(batch, training):
    torch.manual_seed(batch)
    context = PatchContext(24, 32, 4, dropout=0.0).train(training)
    x0 = torch.randn(batch, 16, 32)
    mhsa = context.mhsa

    def reference(x):
        return mhsa(x, x, x, need_weights=False)[0]

    ours = _values_and_grads(context.fused_self_attention, [x0], context)
    _assert_all_close(ours, _values_and_grads(reference, [x0], context))
    with torch.no_grad():  # inference: nn.MultiheadAttention's own fast kernel as the reference
        torch.testing.assert_close(context.fused_self_attention(x0), reference(x0), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("training", [True, False])
@pytest.mark.parametrize("num_queries", [1, 9])
@pytest.mark.parametrize("batch", BATCH_SIZES)
def test_cross_attention_over_one_key_is_multihead_attention_in_training_and_at_inference(batch, num_queries, training):
    torch.manual_seed(batch * 10 + num_queries)
    block = CrossAttentionBlock(32, 4, 2, dropout=0.0).train(training)
    q, kv = torch.randn(batch, num_queries, 32), torch.randn(batch, 1, 32)

    def reference(q, kv):  # the block with nn.MultiheadAttention called on the queries and the one key
        q = block.norm1(q + block.attn(q, kv, kv, need_weights=False)[0])
        return block.norm2(q + block.ffn(q))

    ours = _values_and_grads(block, [q, kv], block)
    expected = _values_and_grads(reference, [q, kv], block)
    _assert_all_close(ours, expected)
    # the softmax over one score has zero gradient: the query and key projections get none from ours (exactly) and
    # none from nn.MultiheadAttention's (to rounding, checked above)
    assert not ours[3][: 2 * 32].any()  # in_proj_weight's q and k rows
    with torch.no_grad():
        torch.testing.assert_close(block(q, kv), reference(q, kv), rtol=1e-5, atol=1e-6)


def test_attention_dropout_over_one_key_drops_or_rescales_each_query_and_head_as_multihead_attention_does():
    """With out_proj the identity, every head of every query's output is either 0 (its one weight dropped) or
    v_proj(x_bar) / (1 - p), for our block as for nn.MultiheadAttention; averaged over draws, the inference value."""
    torch.manual_seed(0)
    hidden, heads, p, draws = 16, 4, 0.5, 100
    block = CrossAttentionBlock(hidden, heads, 2, dropout=p).train()
    attn = block.attn
    with torch.no_grad():
        attn.out_proj.weight.copy_(torch.eye(hidden))
        attn.out_proj.bias.zero_()
    q, kv = torch.randn(2, 9, hidden), torch.randn(2, 1, hidden)
    split = (2, 9, heads, hidden // heads)  # (B, queries, heads, H / heads)
    with torch.no_grad():
        rescaled_value = (block.eval().single_key_attention(kv) / (1 - p)).view(
            2, 1, heads, -1
        )  # v_proj(x_bar) / (1 - p)
        block.train()
        for compute in (lambda: block.single_key_attention(kv, 9), lambda: attn(q, kv, kv, need_weights=False)[0]):
            outputs = torch.stack([compute().view(split) for _ in range(draws)])
            dropped = (outputs == 0).all(-1)
            rescaled = torch.isclose(outputs, rescaled_value.expand(split), rtol=1e-5, atol=1e-6).all(-1)
            assert (dropped | rescaled).all()
            assert 0.4 < dropped.float().mean() < 0.6  # p of the weights dropped
            mean, expected = outputs.mean(0), (1 - p) * rescaled_value.expand(split)
            torch.testing.assert_close(mean, expected, rtol=0.0, atol=0.5 * float(expected.abs().max()))


@pytest.mark.parametrize("attend", ["bottleneck", "patches"])
@pytest.mark.parametrize("batch", BATCH_SIZES)
def test_the_adapter_gives_the_same_outputs_in_training_and_at_inference(batch, attend):
    """No dropout, no Gumbel noise: training mode and inference are the same function."""
    torch.manual_seed(batch)
    adapter = LCLAAAdapter(48, 40, 128, hidden_dim=64, num_heads=4, num_queries=4, score_hidden_dim=64, attend=attend)
    patches, text = torch.randn(batch, 16, 48), torch.randn(batch, 40)
    with torch.no_grad():
        z_train, alpha_train = adapter.train()(patches, text)
        z_eval, alpha_eval = adapter.eval()(patches, text)
    torch.testing.assert_close(z_eval, z_train, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(alpha_eval, alpha_train, rtol=1e-5, atol=1e-7)
