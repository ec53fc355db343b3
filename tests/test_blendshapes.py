import numpy as np
import pytest

from emodiffusion import blendshapes as B


def test_counts_and_apple_order():
    assert len(B.APPLE_52) == 52 and len(set(B.APPLE_52)) == 52
    assert B.MODEL_51 == B.APPLE_52[:51] and "tongueOut" not in B.MODEL_51
    assert B.APPLE_52[17] == "jawOpen" and B.APPLE_52[41] == "browDownLeft"


def test_regions_default_split():
    r = B.DEFAULT_REGIONS
    assert len(r.upper) == 19 and len(r.mouth) == 32
    assert set(r.upper) == set(range(14)) | set(range(41, 46))
    assert "jawOpen" in r.mouth_names and "browInnerUp" in r.upper_names
    assert "cheekSquintLeft" in r.mouth_names  # the documented default


def test_regions_split_numpy_and_torch_and_the_vae_merges_back():
    torch = pytest.importorskip("torch")
    from emodiffusion.models.config import DualVAEConfig, TransformerConfig, VAEConfig
    from emodiffusion.models.vae import DualVAE

    x = np.random.default_rng(0).random((3, 7, 51)).astype(np.float32)
    u, m = B.DEFAULT_REGIONS.split(x)
    assert u.shape == (3, 7, 19) and m.shape == (3, 7, 32)
    t = torch.from_numpy(x)
    tu, tm = B.DEFAULT_REGIONS.split(t)
    np.testing.assert_array_equal(tu.numpy(), u)
    vae = DualVAE(DualVAEConfig(vae=VAEConfig(latent_dim=8, transformer=TransformerConfig(layers=1, heads=2, ff_dim=8))))
    assert torch.equal(vae.merge(vae.split(t)), t)


def test_custom_regions_and_errors():
    r = B.FaceRegions.from_upper_names(list(B.UPPER_FACE_NAMES) + ["CheekSquintLeft", "cheeksquintright"])
    assert len(r.upper) == 21 and len(r.mouth) == 30
    assert B.FaceRegions.from_json(r.to_json()) == r
    with pytest.raises(ValueError):
        B.FaceRegions(upper=(0, 1), mouth=(1, 2))
    with pytest.raises(B.BlendshapeNameError):
        B.FaceRegions.from_upper_names(["browDownLeftt"])


@pytest.mark.parametrize("src", list(B.ORDERS))
@pytest.mark.parametrize("dst", list(B.ORDERS))
def test_roundtrip_every_order(src, dst):
    # A value per channel that identifies it: every order must agree on what each name holds.
    ident = {n.lower(): float(i) for i, n in enumerate(B.APPLE_52)}
    ident["_neutral"] = -1.0
    x = np.array([[ident[n.lower()] for n in B.order(src)]])
    src_names = {n.lower() for n in B.order(src)} - {"_neutral"}
    dst_names = {n.lower() for n in B.order(dst)} - {"_neutral"}
    if not dst_names <= src_names:
        with pytest.raises(B.BlendshapeNameError, match="missing"):
            B.convert(x, src, dst)
        y = B.convert(x, src, dst, fill_missing=0.0)
    else:
        y = B.convert(x, src, dst)
    for j, n in enumerate(B.order(dst)):
        if n.lower() in src_names:
            assert y[0, j] == ident[n.lower()], (src, dst, n)
    if dst_names <= src_names and src_names <= dst_names:
        np.testing.assert_array_equal(B.convert(y, dst, src)[..., [i for i, n in enumerate(B.order(src)) if n != "_neutral"]],
                                      x[..., [i for i, n in enumerate(B.order(src)) if n != "_neutral"]])


def test_livelinkface_order_swaps():
    llf = B.ORDERS["livelinkface"]
    assert llf[15] == "JawRight" and llf[16] == "JawLeft"
    assert llf[21] == "MouthRight" and llf[22] == "MouthLeft"
    assert llf[0] == "EyeBlinkLeft" and llf[-1] == "TongueOut"
    assert [n.lower() for n in llf] != [n.lower() for n in B.APPLE_52]


def test_alphabetical_and_mediapipe():
    assert B.ORDERS["alphabetical52"][0] == "browDownLeft"
    assert B.ORDERS["mediapipe"][0] == "_neutral" and len(B.ORDERS["mediapipe"]) == 52
    assert len(B.ORDERS["alphabetical51"]) == 51


def test_names_case_insensitive_and_errors():
    assert B.canonical("JAWOPEN") == "jawOpen"
    assert B.canonical(" MouthSmileLeft ") == "mouthSmileLeft"
    with pytest.raises(B.BlendshapeNameError, match="did you mean jawOpen"):
        B.canonical("jawOpn", where="take.csv")
    with pytest.raises(B.BlendshapeNameError, match="take.csv"):
        B.canonical("nope", where="take.csv")
    with pytest.raises(B.BlendshapeNameError, match="twice"):
        B.index_map(["jawOpen", "JawOpen"], ["jawOpen"])
    with pytest.raises(ValueError, match="columns"):
        B.reorder(np.zeros((2, 3)), ["jawOpen", "mouthClose"], ["jawOpen"])
    assert B.channel_index("JawOpen") == 17
    with pytest.raises(B.BlendshapeNameError):
        B.channel_index("tongueOut")
