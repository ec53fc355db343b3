import math

import pytest
import torch

from emodiffusion.models.config import TransformerConfig
from emodiffusion.models.layers import (SinusoidalPositionalEncoding, SkipTransformerDecoder, SkipTransformerEncoder,
                                        freeze, inference_kernels, lengths_to_mask, padding_mask, sinusoidal_table)


TINY = TransformerConfig(layers=5, heads=2, ff_dim=32, dropout=0.0)


def test_sinusoidal_table_closed_form_and_no_length_cap():
    pos = torch.tensor([0, 1, 7, 100_000])
    table = sinusoidal_table(pos, 8)
    assert table.shape == (4, 8)
    # dim 0 is sin(p * 1), dim 4 is cos(p * 1); dim 1 is sin(p * 10000^(-1/4))
    assert torch.allclose(table[:, 0], torch.sin(pos.float()), atol=1e-4)
    assert torch.allclose(table[:, 4], torch.cos(pos.float()), atol=1e-4)
    assert torch.allclose(table[2, 1], torch.tensor(math.sin(7 * 10000 ** -0.25)), atol=1e-5)
    # far beyond any learned table: still finite, distinct rows
    pe = SinusoidalPositionalEncoding(16)
    x = torch.zeros(1, 6000, 16)
    out = pe(x)
    assert torch.isfinite(out).all()
    assert not torch.allclose(out[0, 5000], out[0, 5999])


def test_odd_layer_count_splits_into_in_middle_out():
    enc = SkipTransformerEncoder(16, TINY)
    assert len(enc.input_blocks) == 2 and enc.middle_block is not None and len(enc.output_blocks) == 2
    assert all(p.in_features == 32 and p.out_features == 16 for p in enc.skip_projections)
    even = SkipTransformerEncoder(16, TransformerConfig(layers=4, heads=2, ff_dim=32, dropout=0.0))
    assert len(even.input_blocks) == 2 and even.middle_block is None and len(even.output_blocks) == 2


def test_skip_connections_carry_input_activations():
    # Zeroing a skip projection's half that reads the skip changes the output: the skip is used.
    torch.manual_seed(0)
    enc = SkipTransformerEncoder(16, TINY).eval()
    x = torch.randn(2, 7, 16)
    before = enc(x)
    with torch.no_grad():
        enc.skip_projections[0].weight[:, 16:] = 0
    assert not torch.allclose(before, enc(x))


@pytest.mark.parametrize("cls", [SkipTransformerEncoder, SkipTransformerDecoder])
def test_padded_positions_do_not_change_valid_outputs(cls):
    torch.manual_seed(0)
    stack = cls(16, TINY).eval()
    x = torch.randn(1, 9, 16)
    mask = torch.tensor([[True] * 6 + [False] * 3])
    garbage = x.clone()
    garbage[:, 6:] = 1000.0
    mem = torch.randn(1, 2, 16)
    args = () if cls is SkipTransformerEncoder else (mem,)
    if cls is SkipTransformerEncoder:
        a, b, c = stack(x, mask), stack(garbage, mask), stack(x[:, :6])
    else:
        a, b, c = stack(x, mem, mask), stack(garbage, mem, mask), stack(x[:, :6], mem)
    assert torch.allclose(a[:, :6], b[:, :6], atol=1e-5)
    assert torch.allclose(a[:, :6], c, atol=1e-5)
    del args


def test_masks():
    assert lengths_to_mask(torch.tensor([2, 4]), 5).tolist() == [[True, True, False, False, False], [True] * 4 + [False]]
    with pytest.raises(ValueError, match="at least one valid"):
        padding_mask(torch.tensor([[False, False]]))
    with pytest.raises(TypeError, match="bool"):
        padding_mask(torch.ones(1, 2))


def test_freeze():
    m = freeze(torch.nn.Linear(2, 2).train())
    assert not m.training and not any(p.requires_grad for p in m.parameters())


@pytest.mark.parametrize("cls", [SkipTransformerEncoder, SkipTransformerDecoder])
def test_an_all_valid_mask_is_dropped_only_when_generating(cls):
    torch.manual_seed(0)
    stack = cls(16, TINY).eval()
    x, memory = torch.randn(3, 7, 16), torch.randn(3, 5, 16)
    full, part = torch.ones(3, 7, dtype=torch.bool), lengths_to_mask(torch.tensor([7, 4, 6]), 7)
    def run(m, mem_mask=None):
        with torch.no_grad():
            return stack(x, m) if cls is SkipTransformerEncoder else stack(x, memory, m, mem_mask)

    assert torch.equal(stack._key_padding(full), ~full)  # eval alone (a frozen module in training) keeps it
    kept = run(full)
    with inference_kernels():
        assert stack._key_padding(full) is None and torch.equal(stack._key_padding(part), ~part)
        dropped, unmasked, padded = run(full), run(None), run(part)
        if cls is SkipTransformerDecoder:  # queries all valid, memory padded: the memory's mask stays
            short = lengths_to_mask(torch.tensor([5, 3, 5]), 5)
            mixed = run(full, short)
            with torch.no_grad():
                alone = stack(x[1:2], memory[1:2, :3], full[1:2], None)
            assert torch.allclose(mixed[1], alone[0], atol=1e-5) and not torch.allclose(mixed[1], dropped[1], atol=1e-3)
        stack.train()
        assert torch.equal(stack._key_padding(full), ~full)  # training keeps every mask
        stack.eval()
    assert torch.equal(dropped, unmasked)
    assert torch.allclose(kept, dropped, atol=1e-5)  # masking nothing changes nothing but rounding
    assert torch.allclose(padded, run(part), atol=1e-6)  # a padded batch is masked either way


def test_an_encoder_asked_for_its_first_rows_computes_only_those_in_its_last_block_while_generating():
    torch.manual_seed(0)
    for layers in (1, 3, 4):  # the final block a middle block, an output block after a middle, after none
        stack = SkipTransformerEncoder(16, TransformerConfig(layers=layers, heads=2, ff_dim=32, dropout=0.0)).eval()
        x = torch.randn(3, 9, 16)
        part = lengths_to_mask(torch.tensor([9, 5, 7]), 9)
        blocked = torch.zeros(9, 9, dtype=torch.bool)
        blocked[4:, :4] = True  # as audio_cache.audio_only_mask: later rows may not see the first 4
        blocked[:4, 7:] = True  # and kept rows that may not see the last two (the kept rows' own mask)
        with torch.no_grad():
            for mask, attn in ((None, None), (part, None), (None, blocked), (part, blocked)):
                whole = stack(x, mask, attn)
                with inference_kernels():
                    rows = stack(x, mask, attn, keep=4)
                    assert stack(x, mask, attn).shape == (3, 9, 16)  # no keep: every row
                assert rows.shape == (3, 4, 16), rows.shape
                assert torch.allclose(rows, whole[:, :4], atol=1e-5), (layers, mask is None, attn is None,
                                                                       float((rows - whole[:, :4]).abs().max()))
            assert stack(x, part, keep=4).shape == (3, 9, 16)  # outside generation: the whole stack, as trained
        stack.train()
        with inference_kernels():
            assert stack(x, part, keep=4).shape == (3, 9, 16)  # training mode: never shortened


def test_position_tables_are_cached_bit_for_bit_and_never_saved():
    pos = SinusoidalPositionalEncoding(16)
    x = torch.randn(2, 9, 16)
    fresh = x + sinusoidal_table(torch.arange(3, 12), 16)
    first, again = pos(x, 3), pos(x, 3)
    assert torch.equal(first, fresh) and torch.equal(again, fresh)  # the cached table is the computed one
    assert (3, 9, x.device) in pos._tables and pos.state_dict() == {}
    assert torch.equal(pos(x[:, :5], 3), x[:, :5] + sinusoidal_table(torch.arange(3, 8), 16))  # another key
    with torch.inference_mode():
        pos(torch.randn(1, 4, 16))
    assert (0, 4, x.device) not in pos._tables  # an inference tensor would poison later training use
    for n in range(70):  # bounded: lengths vary with the audio
        pos(torch.randn(1, n + 1, 16))
    assert len(pos._tables) <= 64
