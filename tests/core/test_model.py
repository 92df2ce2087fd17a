import numpy as np
import pytest
import torch

from nit_addon.model import NIT, ModelConfig


@pytest.fixture(scope="module")
def bodies(template):
    g = torch.Generator().manual_seed(0)
    v = torch.from_numpy(template.neutral)[None].repeat(2, 1, 1)
    return v + 0.01 * torch.randn(v.shape, generator=g), v * 1.05


def _trained_a_little(model, bodies, steps=2):
    src, ident = bodies
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    target = src * 1.02
    for _ in range(steps):
        loss = ((model(src, ident, base=src) - target) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return model


def test_output_is_the_base_before_training(template, bodies):
    src, ident = bodies
    torch.manual_seed(0)
    prior_based = NIT(ModelConfig(base="prior"), template.levels)
    base = src + 0.1
    assert torch.equal(prior_based(src, ident, base=base), base)
    assert torch.equal(NIT(ModelConfig(base="source"), template.levels)(src, ident), src)


def test_prior_based_model_needs_its_base(template, bodies):
    with pytest.raises(ValueError, match="base=M_init"):
        NIT(ModelConfig(base="prior"), template.levels)(*bodies)


def test_full_resolution_output_and_every_parameter_learns(template, bodies):
    torch.manual_seed(0)
    model = NIT(ModelConfig(), template.levels)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    _trained_a_little(model, bodies)
    out = model(*bodies, base=bodies[0])
    assert out.shape == (2, 13718, 3)
    assert all(not torch.equal(before[k], v) for k, v in model.state_dict().items())


def test_translation_moves_the_result_with_the_source(template, bodies):
    torch.manual_seed(0)
    model = _trained_a_little(NIT(ModelConfig(), template.levels), bodies)
    src, ident = bodies
    shift = torch.tensor([3.0, -2.0, 0.5])
    with torch.no_grad():
        a = model(src, ident, base=src)
        b = model(src + shift, ident - shift, base=src + shift)
    assert torch.allclose(b, a + shift, atol=1e-5)


def test_level1_prediction_matches_full_resolution_at_kept_vertices(template, bodies):
    torch.manual_seed(0)
    model = _trained_a_little(NIT(ModelConfig(), template.levels), bodies)
    src, ident = bodies
    kept = torch.from_numpy(template.levels[1].down.indices.astype(np.int64))
    with torch.no_grad():
        full = model(src, ident, base=src)
        l1, _ = model.forward_level1(src, ident, base=src)
    assert torch.allclose(full[:, kept], l1, atol=1e-5)
