"""lrbo_lib.models: the checkpoint format (no pickles, ever) and the NumPy inference of the
shipped networks, which must agree with the torch modules they were trained as."""

import io
import json
import pickle
import zipfile

import numpy as np
import pytest

from lrbo_lib.detection.learned import prepare_points
from lrbo_lib.detection.nets import (
    SCORE_FEATURES,
    DetectionNet,
    ScoreHead,
    ScoreModel,
    SegmentationModel,
    detection_weights,
    graph_inputs,
    score_weights,
)
from lrbo_lib.models import (
    MODELS_DIR,
    CheckpointError,
    load_checkpoint,
    resolve_device,
    save_checkpoint,
    weights_path,
)
from lrbo_lib.registration.nets import (
    DEFAULT_WEIGHTS,
    RegistrationModel,
    RegistrationNet,
    neighbours,
    point_features,
    reference_inputs,
)

SHIPPED = {"detection_ur5e.npz": "detection-segmentation",
           "detection_ur5e_score.npz": "detection-score",
           "registration_ur5e.npz": "registration"}
ATOL = RTOL = 1e-4


def _torch():
    return pytest.importorskip("torch")


def _state(torch, arrays):
    return {k: torch.from_numpy(np.asarray(v, np.float32)) for k, v in arrays.items()}


# ------------------------------------------------------------------ shipped files
@pytest.mark.parametrize("name, kind", sorted(SHIPPED.items()))
def test_shipped_weights_are_checkpoints_of_their_kind(name, kind):
    p = weights_path(name)
    assert p.parent == MODELS_DIR and p.is_file()
    header, arrays = load_checkpoint(p, kind)
    assert header["format"] == "lrbo-checkpoint" and header["kind"] == kind
    assert header["version"] == 1 and arrays
    assert all(isinstance(v, np.ndarray) and v.dtype != object for v in arrays.values())
    others = set(SHIPPED.values()) - {kind}
    with pytest.raises(CheckpointError, match=f"holds '{kind}' weights"):
        load_checkpoint(p, sorted(others)[0])


def test_shipped_paths():
    assert detection_weights("ur5e") == weights_path("detection_ur5e.npz")
    assert score_weights(detection_weights("ur5e")) == weights_path("detection_ur5e_score.npz")
    assert DEFAULT_WEIGHTS == weights_path("registration_ur5e.npz")


# ------------------------------------------------------- NumPy == torch on the weights
def test_segmentation_numpy_matches_torch(eye_to_hand_sim):
    torch = _torch()
    header, arrays = load_checkpoint(detection_weights("ur5e"), "detection-segmentation")
    hp = header["hparams"]
    V, idx = prepare_points(eye_to_hand_sim.capture.points_cam, voxel_m=hp["voxel_m"])
    shape, near, far, pn, pf, _ = graph_inputs(V)
    numpy_logits = SegmentationModel(arrays, hp).logits(shape, near, far, pn, pf)
    net = DetectionNet(hp["dim"], hp["hidden"])
    net.load_state_dict(_state(torch, arrays))  # strict: the same parameter names
    with torch.no_grad():
        torch_logits = net.eval()(*[torch.from_numpy(a) for a in (shape, near, far, pn, pf)])
    assert len(V) > 500 and numpy_logits.shape == (len(V),)
    np.testing.assert_allclose(numpy_logits, torch_logits.numpy(), rtol=RTOL, atol=ATOL)
    # and the network sees the base: the labelled base voxels score higher than the rest
    base = eye_to_hand_sim.scan.labels[idx] == 1
    assert base.sum() > 20
    assert np.median(numpy_logits[base]) > 0 > np.median(numpy_logits[~base])


def test_score_head_numpy_matches_torch():
    torch = _torch()
    _, arrays = load_checkpoint(score_weights(detection_weights("ur5e")), "detection-score")
    model = ScoreModel(arrays)
    head = ScoreHead(len(SCORE_FEATURES))
    head.load_state_dict(_state(torch, {k: v for k, v in arrays.items()
                                        if not k.startswith("_")}))
    rng = np.random.default_rng(0)
    X = rng.uniform(0.0, 1.0, (64, len(SCORE_FEATURES))).astype(np.float32)
    Z = (X - arrays["_mu"]) / arrays["_sd"]
    with torch.no_grad():
        p_torch = torch.sigmoid(head.eval()(torch.from_numpy(Z.astype(np.float32)))[:, 0])
    p_numpy = np.array([model(x) for x in X])
    np.testing.assert_allclose(p_numpy, p_torch.numpy(), rtol=RTOL, atol=ATOL)
    assert p_numpy.min() >= 0.0 and p_numpy.max() <= 1.0 and np.ptp(p_numpy) > 0.01


def test_registration_numpy_matches_torch(reference_model, render_reference):
    torch = _torch()
    _, model, normals = reference_model
    _, arrays = load_checkpoint(DEFAULT_WEIGHTS, "registration")
    np_net = RegistrationModel(arrays)
    net = RegistrationNet()
    net.load_state_dict(_state(torch, arrays))
    net.eval()
    ref_pts, ref_feats, ref_nbr = reference_inputs(model, normals)
    P, _ = render_reference(40.0, seed=1)
    pts, feats = point_features(P)
    pts, feats = pts[:400], feats[:400]
    nbr = neighbours(pts)
    with torch.no_grad():
        enc_t = net.encode(torch.from_numpy(ref_feats), torch.from_numpy(ref_nbr)).numpy()
    enc_n = np_net.encode(ref_feats, ref_nbr)
    np.testing.assert_allclose(enc_n, enc_t, rtol=RTOL, atol=ATOL)
    with torch.no_grad():
        lg_t, ov_t = net(torch.from_numpy(feats), torch.from_numpy(nbr),
                         torch.from_numpy(enc_t))
    lg_n, ov_n = np_net.match(feats, nbr, enc_n)
    assert lg_n.shape == (len(pts), len(ref_pts)) and ov_n.shape == (len(pts),)
    np.testing.assert_allclose(lg_n, lg_t.numpy(), rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(ov_n, ov_t.numpy(), rtol=RTOL, atol=ATOL)


# ------------------------------------------------------------ the checkpoint format
def test_round_trip(tmp_path):
    arrays = {"a.weight": np.arange(12, dtype=np.float32).reshape(3, 4),
              "b": np.array([1, 2, 3], np.int64), "log_scale": np.float32(0.5)}
    p = save_checkpoint(tmp_path / "sub" / "w.npz", "registration", arrays,
                        hparams={"dim": 64, "voxel_m": 0.025}, version=3,
                        meta={"seed": 1, "note": "ü"})
    assert p == tmp_path / "sub" / "w.npz" and zipfile.is_zipfile(p)
    header, back = load_checkpoint(p, "registration", version=3)
    assert header == {"format": "lrbo-checkpoint", "kind": "registration", "version": 3,
                      "hparams": {"dim": 64, "voxel_m": 0.025},
                      "meta": {"seed": 1, "note": "ü"}}
    assert set(back) == set(arrays)
    for k, v in arrays.items():
        np.testing.assert_array_equal(back[k], v)
        assert back[k].dtype == np.asarray(v).dtype


def test_save_refuses_what_it_cannot_store_safely(tmp_path):
    with pytest.raises(ValueError, match="object arrays"):
        save_checkpoint(tmp_path / "w.npz", "registration",
                        {"w": np.array([{"a": 1}], dtype=object)})
    with pytest.raises(ValueError, match="reserved"):
        save_checkpoint(tmp_path / "w.npz", "registration", {"__header__": np.zeros(1)})


def test_wrong_kind_and_version(tmp_path):
    p = save_checkpoint(tmp_path / "w.npz", "detection-score", {"w": np.zeros(2)})
    with pytest.raises(CheckpointError, match="holds 'detection-score' weights, expected "
                                              "'registration'"):
        load_checkpoint(p, "registration")
    with pytest.raises(CheckpointError, match="layout version 1, this lrbo reads version 2"):
        load_checkpoint(p, "detection-score", version=2)


def test_missing_file_names_the_path(tmp_path):
    p = tmp_path / "nowhere" / "w.npz"
    with pytest.raises(FileNotFoundError, match=str(p).replace(".", r"\.")):
        load_checkpoint(p, "registration")


def test_not_a_checkpoint(tmp_path):
    plain = tmp_path / "plain.npz"
    np.savez(plain, w=np.zeros(3))  # an npz without the header
    with pytest.raises(CheckpointError, match="no '__header__'"):
        load_checkpoint(plain, "registration")
    text = tmp_path / "text.npz"
    text.write_text("hello")
    with pytest.raises(CheckpointError, match="not an lrbo checkpoint"):
        load_checkpoint(text, "registration")
    bad = save_checkpoint(tmp_path / "fmt.npz", "registration", {"w": np.zeros(1)})
    with zipfile.ZipFile(bad) as z:  # same file, another format name in the header
        members = {n: z.read(n) for n in z.namelist()}
    buf = io.BytesIO()
    np.save(buf, np.frombuffer(json.dumps({"format": "other", "kind": "registration",
                                           "version": 1}).encode(), np.uint8))
    members["__header__.npy"] = buf.getvalue()
    with zipfile.ZipFile(bad, "w") as z:
        for n, b in members.items():
            z.writestr(n, b)
    with pytest.raises(CheckpointError, match="format 'other'"):
        load_checkpoint(bad, "registration")


# --------------------------------------------------------- pickles never execute
class _Boom:
    """Unpickling this creates ``path``: proof that a loader ran pickle."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_the_marker_works(tmp_path):
    marker = tmp_path / "executed"
    pickle.loads(pickle.dumps(_Boom(marker))).close()
    assert marker.exists()


def test_object_array_inside_an_npz_is_refused(tmp_path):
    marker = tmp_path / "executed"
    p = tmp_path / "evil.npz"
    header = save_checkpoint(tmp_path / "ok.npz", "registration", {"w": np.zeros(1)})
    with np.load(header) as z:
        h = z["__header__"]
    np.savez(p, __header__=h, w=np.array([_Boom(marker)], dtype=object))
    with pytest.raises(CheckpointError, match="pickled data"):
        load_checkpoint(p, "registration")
    assert not marker.exists()


def test_pickle_renamed_npz_is_refused(tmp_path):
    marker = tmp_path / "executed"
    p = tmp_path / "evil.npz"
    p.write_bytes(pickle.dumps({"w": _Boom(marker)}))
    with pytest.raises(CheckpointError, match="pickled files"):
        load_checkpoint(p, "registration")
    assert not marker.exists()


def test_torch_save_renamed_npz_is_refused(tmp_path):
    """torch.save writes a zip archive holding data.pkl: a zip, but not of .npy arrays."""
    torch = _torch()
    marker = tmp_path / "executed"
    p = tmp_path / "weights.npz"
    torch.save({"w": torch.zeros(3), "boom": _Boom(marker)}, p)
    assert zipfile.is_zipfile(p)
    with pytest.raises(CheckpointError, match="not .npy arrays"):
        load_checkpoint(p, "registration")
    legacy = tmp_path / "legacy.npz"
    torch.save({"w": torch.zeros(3)}, legacy, _use_new_zipfile_serialization=False)
    with pytest.raises(CheckpointError, match="pickled files"):
        load_checkpoint(legacy, "registration")
    assert not marker.exists()


def test_pickle_member_beside_a_valid_header_is_refused(tmp_path):
    marker = tmp_path / "executed"
    p = save_checkpoint(tmp_path / "w.npz", "registration", {"w": np.zeros(3)})
    with zipfile.ZipFile(p, "a") as z:
        z.writestr("payload.pkl", pickle.dumps(_Boom(marker)))
    with pytest.raises(CheckpointError, match="payload.pkl"):
        load_checkpoint(p, "registration")
    assert not marker.exists()


# ------------------------------------------------------------------------ devices
def test_resolve_device():
    assert resolve_device("cpu") == "cpu"
    with pytest.raises(ValueError, match="device must be 'cpu', 'cuda' or 'auto', got 'gpu'"):
        resolve_device("gpu")
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        assert resolve_device("auto") == "cuda" and resolve_device("cuda") == "cuda"
    else:
        assert resolve_device("auto") == "cpu"
        with pytest.raises(ValueError, match="torch sees no CUDA device"):
            resolve_device("cuda")


def _cuda():
    torch = pytest.importorskip("torch")
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    return torch


def test_cuda_inference_matches_numpy(eye_to_hand_sim, reference_model):
    """device='cuda' runs the torch modules on the GPU: the same answers as NumPy."""
    _cuda()
    header, arrays = load_checkpoint(detection_weights("ur5e"), "detection-segmentation")
    hp = header["hparams"]
    V, _ = prepare_points(eye_to_hand_sim.capture.points_cam, voxel_m=hp["voxel_m"])
    inputs = graph_inputs(V)[:5]
    np.testing.assert_allclose(SegmentationModel(arrays, hp, "cuda").logits(*inputs),
                               SegmentationModel(arrays, hp).logits(*inputs),
                               rtol=1e-3, atol=1e-3)
    _, model, normals = reference_model
    _, reg = load_checkpoint(DEFAULT_WEIGHTS, "registration")
    _, feats, nbr = reference_inputs(model, normals)
    np.testing.assert_allclose(RegistrationModel(reg, "cuda").encode(feats, nbr),
                               RegistrationModel(reg).encode(feats, nbr), rtol=1e-3, atol=1e-3)
