"""GeoDexGrasp end to end on tiny configs: stages train, samples are valid, files round-trip,
the sampled distribution is exactly SE(3)-equivariant, the CLI trains and resumes."""

from __future__ import annotations

import json

import pytest
import torch
from test_data_dataset import build_dataset

from equigrasp.cli import main
from equigrasp.data.dataset import GraspDataset, collate_grasps
from equigrasp.errors import InvalidInputError
from equigrasp.eval.equivariance import EquivarianceConfig, measure_equivariance
from equigrasp.methods.base import GraspGenerator
from equigrasp.methods.coupled import CoupledConfig, CoupledDiffusion
from equigrasp.methods.geodexgrasp import GeoDexGrasp, GeoDexGraspConfig
from equigrasp.methods.geodexgrasp.train import (
    load_encoder,
    pretrain,
    train_geodexgrasp,
)
from equigrasp.methods.training import TrainConfig, load_best, read_best, read_log
from equigrasp.models.denoiser import with_context
from equigrasp.models.pretrain import PretrainConfig

ENCODER = {"vn": {"latent_dim": 8, "out_dim": 16, "num_layers": 1, "num_heads": 2, "knn": 8}, "min_points": 16}
TINY = {"num_points": 256, "denoiser_points": 128, "encoder": ENCODER, "hand_points": 64,
        "ipdf": {"hidden_sizes": [32, 32], "num_queries": 64, "grid_level": 1, "mix_channels": 8},
        "denoiser": {"width": 32, "heads": 2, "layers": 1,
                     "encoder": {"num_tokens": 16, "k": 8, "width": 32, "layers": 0, "heads": 2}}}
VN_STAGE3 = {"stage3": "vn", "denoiser": {"num_tokens": 16, "k": 8, "channels": 4, "width": 32, "heads": 2,
                                          "layers": 1}}


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("geodexgrasp_data")
    build_dataset(root)
    return root


def tiny(**changes) -> GeoDexGraspConfig:
    return GeoDexGraspConfig.from_dict(TINY | changes)


def batch_of(data, stage, step=0, seed=0):
    dataset = GraspDataset(data, "train", num_points=256)
    batch = collate_grasps([dataset[i] for i in range(len(dataset))])
    batch.update(stage=stage, step=step, generator=torch.Generator().manual_seed(seed))
    return batch


def cloud_of(data):
    batch = batch_of(data, "joint")
    return torch.cat([batch["points"][0], batch["normals"][0]], dim=1)


def fitted(data, coupled: bool = False, **changes) -> GeoDexGrasp:
    """A tiny GeoDexGrasp (``coupled``: the coupled baseline, :mod:`equigrasp.methods.coupled`) with
    its normaliser fitted."""
    model = CoupledDiffusion(CoupledConfig.from_dict(TINY | changes)) if coupled else GeoDexGrasp(tiny(**changes))
    batch = batch_of(data, "joint")
    model.fit_normalizer(batch["points"], batch["grasp"])
    return model


@pytest.mark.parametrize("stage,term,stage3", [("rotation", "loss/rotation_nll", "points"),
                                              ("pose", "loss/noise", "points"), ("pose", "loss/noise", "vn")])
def test_each_stage_lowers_its_loss(data, stage, term, stage3):
    model = fitted(data, **(VN_STAGE3 if stage3 == "vn" else {}))
    optimizer = torch.optim.Adam(model.stage_parameters(stage), lr=3e-3)
    values = []
    for step in range(40):
        loss, logs = model.loss(batch_of(data, stage, step=step, seed=step % 4))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        values.append(logs[term])
    assert sum(values[-5:]) < 0.8 * sum(values[:5]), values


def test_joint_stage_logs_every_named_term(data):
    loss, logs = fitted(data).loss(batch_of(data, "joint", step=500))
    assert torch.isfinite(loss)
    assert {"loss/rotation_nll", "loss/directions", "loss/noise", "loss/contact", "loss/penetration"} <= set(logs)
    assert logs["physics_weight"] == 1.0  # joint tuning: full physics weight
    _, logs = fitted(data).loss(batch_of(data, "pose", step=250))
    assert logs["physics_weight"] == 0.5  # the pose stage ramps: step 250 of physics_ramp_steps 500


@pytest.mark.parametrize("coupled", [False, True])
@pytest.mark.parametrize("stage3", ["points", "vn"])
def test_samples_are_valid_grasps(data, coupled, stage3):
    model = fitted(data, coupled=coupled, **(VN_STAGE3 if stage3 == "vn" else {}))
    assert isinstance(model, GraspGenerator)
    grasps = model.sample(cloud_of(data), 12, generator=torch.Generator().manual_seed(1))
    assert grasps.rotation.shape == (12, 3, 3) and grasps.translation.shape == (12, 3)
    assert grasps.joints.shape == (12, model.hand.dof) and grasps.hand == "shadow"
    assert torch.isfinite(grasps.joints).all() and torch.isfinite(grasps.translation).all()
    eye = torch.eye(3).expand(12, 3, 3)
    torch.testing.assert_close(grasps.rotation.transpose(1, 2) @ grasps.rotation, eye, atol=1e-5, rtol=0)
    assert torch.allclose(torch.linalg.det(grasps.rotation), torch.ones(12), atol=1e-5)
    limits = model.hand.joint_limits
    assert (grasps.joints >= limits[:, 0] - 1e-6).all() and (grasps.joints <= limits[:, 1] + 1e-6).all()


def test_every_sampler_runs_and_guidance_descends_the_physics_cost(data):
    model = fitted(data)
    hand = model.hand
    with torch.no_grad():  # put the palm at the object's centre: deep penetration for guidance to remove
        joints = model.normalizer.mean[None, 3:]
        links = hand.forward_kinematics(torch.eye(3)[None], torch.zeros(1, 3), joints)
        model.normalizer.mean[:3] = -links[0, hand.link_index(hand.spec.palm_link), :3, 3]
        model.normalizer.std[:3] = 0.01
    cloud = cloud_of(data)
    plain = model.sample(cloud, 6, generator=torch.Generator().manual_seed(2))
    for name, steps in (("ddpm", 100), ("ddim", 10), ("dpmsolver++", 10)):
        g = model.sample(cloud, 6, generator=torch.Generator().manual_seed(2), sampler=name, steps=steps)
        assert torch.isfinite(g.translation).all()
    guided = GeoDexGrasp(model.config.replace(guidance_scale=0.01))
    guided.load_state_dict(model.state_dict())
    g = guided.sample(cloud, 6, generator=torch.Generator().manual_seed(2))
    torch.testing.assert_close(g.rotation, plain.rotation)  # guidance acts on stage 3 only
    assert not torch.allclose(g.translation, plain.translation)
    # the guidance direction is a descent direction of the physics cost (here alone, no denoiser)
    rotation = torch.eye(3).expand(4, 3, 3)
    features = model.features(cloud[None, :, :3])
    canon, normals = model.canonical(cloud[None, :, :3], cloud[None, :, 3:], features, rotation)
    h = 0.5 * torch.randn(4, model.config.pose_dim, generator=torch.Generator().manual_seed(0))
    before = model.physics_terms(h, rotation, canon, normals)[1].mean()
    for _ in range(10):
        h = h - 0.05 * model.guidance_gradient(h, rotation, canon, normals)
    after = model.physics_terms(h, rotation, canon, normals)[1].mean()
    assert after < 0.6 * before, (after, before)


def test_save_load_reproduces_samples_exactly(data, tmp_path):
    model = fitted(data)
    model.save_pretrained(tmp_path / "m")
    again = GeoDexGrasp.from_pretrained(tmp_path / "m")
    cloud = cloud_of(data)
    a = model.sample(cloud, 8, generator=torch.Generator().manual_seed(3))
    b = again.sample(cloud, 8, generator=torch.Generator().manual_seed(3))
    for name in ("rotation", "translation", "joints"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    assert json.loads((tmp_path / "m" / "config.json").read_text())["config"]["num_points"] == 256


@pytest.mark.parametrize("stage3,local", [("points", False), ("vn", False), ("vn", True)])
def test_sampling_is_exactly_se3_equivariant_and_the_coupled_model_is_not(data, stage3, local):
    cloud = cloud_of(data)
    config = EquivarianceConfig(transforms=3, translation_std=0.1)
    model = fitted(data, local_geometry=local, **(VN_STAGE3 if stage3 == "vn" else {}))
    result = measure_equivariance(model, cloud, 8, config)
    # local_geometry's nearest cloud points are found in float32 and can swap on near-ties
    tolerance = 1e-3 if local else 1e-4
    assert result["rotation_deg"]["max"] < 0.05, result
    assert result["translation_m"]["max"] < tolerance, result
    assert result["joint_rad"]["max"] < tolerance, result
    coupled = measure_equivariance(fitted(data, coupled=True), cloud, 8, config)
    assert coupled["rotation_deg"]["max"] > 1.0, coupled  # the tool sees the difference


@pytest.mark.parametrize("stage3", ["points", "vn"])
def test_local_geometry_shows_stage_3_the_nearest_cloud_point_of_each_hand_point(data, stage3):
    model = fitted(data, local_geometry=True, **(VN_STAGE3 if stage3 == "vn" else {}))
    hand_points = int(model.hand.contact_link_index.shape[0]) + model.config.hand_points
    assert model.config.context_dim == 4 * hand_points == model.denoiser.config.context_dim
    assert fitted(data).local_context(torch.zeros(2, model.config.pose_dim), None, torch.zeros(1, 5, 3), None) is None
    batch = batch_of(data, "pose")
    R = batch["grasp"].rotation[:2].float()
    features = model.features(batch["points"][:2])
    cloud, normals = model.canonical(batch["points"][:2], batch["normals"][:2], features, R)
    h = model.normalizer.normalize(model.pose_vector(R, batch["grasp"].translation[:2].float(),
                                                     batch["grasp"].joints[:2].float(), features.centroid))
    local = model.local_context(h, R, cloud, normals).view(2, hand_points, 4)
    pads, surface = model._hand_points(h, R)
    hand = torch.cat([pads, surface], dim=1)
    for b in range(2):  # brute force, one hand point at a time
        for i in (0, 50, hand_points - 1):
            gap = cloud[b] - hand[b, i]
            j = int(gap.norm(dim=1).argmin())
            outside = (hand[b, i] - cloud[b, j]) @ normals[b, j]  # > 0: outside the surface
            want = torch.cat([gap[j], outside[None]]) / 0.02
            torch.testing.assert_close(local[b, i], want.clamp(-3, 3), atol=1e-4, rtol=1e-4)
    assert float(local.abs().max()) <= 3.0
    # what it reads changes the prediction: a cloud point moved next to the hand moves the output
    moved = cloud.clone()
    moved[:, 0] = hand[:, 0] + 0.001
    assert not torch.allclose(model.local_context(h, R, moved, normals), model.local_context(h, R, cloud, normals))
    with pytest.raises(InvalidInputError, match="normals"):
        model.local_context(h, R, cloud, None)
    points_only = model.sample(cloud_of(data)[:, :3], 4)  # normals are estimated when not given
    assert torch.isfinite(points_only.translation).all()
    loss, logs = model.loss(batch)
    assert torch.isfinite(loss) and logs["loss/noise"] > 0
    with pytest.raises(InvalidInputError, match="derived"):
        tiny(denoiser={"context_dim": 4})
    with pytest.raises(InvalidInputError, match="context must be"):
        with_context(h, None, 8)
    with pytest.raises(InvalidInputError, match="takes no context"):
        with_context(h, torch.zeros(2, 8), 0)


def test_bad_inputs_are_clear_errors(data, tmp_path):
    model = fitted(data)
    with pytest.raises(InvalidInputError, match="NaN"):
        model.sample(torch.full((64, 3), float("nan")), 4)
    with pytest.raises(InvalidInputError, match="stage"):
        model.loss(batch_of(data, "everything"))
    with pytest.raises(InvalidInputError, match="unknown GeoDexGrasp config fields"):
        GeoDexGraspConfig.from_dict({"bogus": 1})
    with pytest.raises(InvalidInputError, match="unknown hand"):
        GeoDexGraspConfig(hand="nohand")
    with pytest.raises(InvalidInputError, match="derived"):
        GeoDexGraspConfig(ipdf={"num_vectors": 3})
    with pytest.raises(InvalidInputError, match="no config.json"):
        GeoDexGrasp.from_pretrained(tmp_path)
    model.save_pretrained(tmp_path / "m")
    (tmp_path / "m" / "model.safetensors").write_bytes(b"junk")
    with pytest.raises(InvalidInputError, match="cannot load"):
        GeoDexGrasp.from_pretrained(tmp_path / "m")


def test_pretrain_then_train_with_a_frozen_encoder_and_resume(data, tmp_path):
    encoder = pretrain(["primitives/sphere_r040", "primitives/box_x060_y060_z060"], tmp_path / "enc",
                       PretrainConfig(encoder=ENCODER, num_recon_points=64, shape_hidden=32, pose_hidden=8),
                       TrainConfig(steps=3, batch_size=2, log_every=1), num_points=256, log=None)
    assert load_encoder(tmp_path / "enc").config == encoder.config
    train = TrainConfig(steps=1, batch_size=4, log_every=1, checkpoint_every=2)
    steps = {"rotation": 3, "pose": 3, "joint": 2}
    model = train_geodexgrasp(data, tmp_path / "run", tiny(), train, steps, encoder=tmp_path / "enc", log=None)
    for key, value in load_encoder(tmp_path / "enc").state_dict().items():
        assert torch.equal(model.encoder.state_dict()[key], value), key  # frozen
    assert [s for s, _ in read_log(tmp_path / "run" / "pose" / "log.csv")["loss"]] == [1, 2, 3]
    again = train_geodexgrasp(data, tmp_path / "run", tiny(), train, steps | {"joint": 4}, encoder=tmp_path / "enc",
                              log=None)  # the last stage resumes from its checkpoint
    assert [s for s, _ in read_log(tmp_path / "run" / "joint" / "log.csv")["loss"]] == [1, 2, 3, 4]
    assert [s for s, _ in read_log(tmp_path / "run" / "pose" / "log.csv")["loss"]] == [1, 2, 3]  # untouched
    loaded = GeoDexGrasp.from_pretrained(tmp_path / "run" / "model")
    torch.testing.assert_close(loaded.state_dict(), again.state_dict(), rtol=0, atol=0)
    with pytest.raises(InvalidInputError, match="later stage"):  # joint already started from pose's 3 steps
        train_geodexgrasp(data, tmp_path / "run", tiny(), train, steps | {"pose": 5}, encoder=tmp_path / "enc",
                          log=None)


def test_ablation_switches_remove_what_they_name(data):
    batch = batch_of(data, "joint")
    model = fitted(data, condition_rotation=False, directions="none", condition_shape=False)
    features = model.features(batch["points"])
    other = model.features(batch["points"].flip(0) * 1.3)  # other objects, other sizes
    R = batch["grasp"].rotation
    xi, xi_other = model.xi(features, None), model.xi(other, None)
    torch.testing.assert_close(model.ipdf.log_prob(xi, None, R[:, None]), model.ipdf.log_prob(xi_other, None, R[:, None]))
    shape, scale = model.shape_condition(features)
    assert torch.equal(shape, torch.zeros_like(features.invariant)) and torch.equal(scale, torch.ones_like(features.scale))
    loss, logs = model.loss(batch)
    assert torch.isfinite(loss) and "loss/rotation_nll" in logs
    full = fitted(data, directions="none")
    a, b = full.features(batch["points"]), full.features(batch["points"].flip(0) * 1.3)
    assert not torch.allclose(full.ipdf.log_prob(full.xi(a, None), None, R[:, None]),
                              full.ipdf.log_prob(full.xi(b, None), None, R[:, None]))
    with pytest.raises(InvalidInputError, match="directions='none'"):
        tiny(condition_rotation=False)


def test_cached_features_follow_rotation_and_scale_augmentation_exactly(data):
    from equigrasp.data.augment import Augmentation
    from equigrasp.methods.geodexgrasp.train import FeatureCache

    model = GeoDexGrasp(tiny())
    dataset = GraspDataset(data, "train", num_points=256, augment=Augmentation(rotation=True, scale_range=(0.8, 1.25)))
    cache = FeatureCache(model, dataset)
    dataset.set_epoch(3)
    batch = collate_grasps([dataset[i] for i in range(len(dataset))])
    cached = cache(batch["object_id"], batch["transform"])
    with torch.no_grad():
        direct = model.features(batch["points"].float())
    for name in ("equivariant", "invariant", "centroid", "scale"):
        torch.testing.assert_close(getattr(cached, name), getattr(direct, name), atol=2e-4, rtol=1e-3, msg=name)
    assert not torch.allclose(batch["transform"]["rotation"][0], torch.eye(3))
    with pytest.raises(InvalidInputError, match="jitter"):
        FeatureCache(model, GraspDataset(data, "train", num_points=256, augment=Augmentation(jitter_std=0.001)))


def test_each_stage_ends_on_its_best_validation_step(data, tmp_path):
    train = TrainConfig(steps=1, batch_size=4, log_every=1, checkpoint_every=1, lr=0.05)
    steps = {"rotation": 3, "pose": 3}
    model = train_geodexgrasp(data, tmp_path / "run", tiny(), train, steps, log=None)
    for stage in steps:
        log = read_log(tmp_path / "run" / stage / "log.csv")
        values = dict(log["val/loss"])
        assert sorted(values) == [1, 2, 3]
        best = read_best(tmp_path / "run" / stage)
        assert best["step"] == min(values, key=values.get)
    kept = GeoDexGrasp(tiny())
    load_best(tmp_path / "run" / "pose", kept)
    torch.testing.assert_close(model.state_dict(), kept.state_dict(), rtol=0, atol=0)
    plain = train_geodexgrasp(data, tmp_path / "plain", tiny(), train, steps, val_split=None, log=None)
    assert not any(k.startswith("val/") for k in read_log(tmp_path / "plain" / "pose" / "log.csv"))
    assert read_best(tmp_path / "plain" / "pose") is None and plain is not None


def test_cli_trains_a_tiny_model(data, tmp_path, capsys):
    (tmp_path / "tiny.json").write_text(json.dumps(TINY))
    code = main(["train", "geodexgrasp", "--data", str(data), "--out", str(tmp_path / "run"), "--config",
                 str(tmp_path / "tiny.json"), "--steps-rotation", "2", "--steps-pose", "2", "--batch-size", "4",
                 "--log-every", "1"])
    out, err = capsys.readouterr()
    # progress on stderr (README), the summary alone on stdout
    assert code == 0 and out.splitlines() == [line for line in out.splitlines() if line.startswith("wrote")]
    assert "eta 0:0" in err and "stage rotation" in err and "wrote" in out
    assert (tmp_path / "run" / "model" / "model.safetensors").is_file()
    assert main(["train", "geodexgrasp", "--data", str(data), "--out", str(tmp_path / "run"), "--config",
                 str(tmp_path / "tiny.json"), "--steps-rotation", "2", "--steps-pose", "2", "--batch-size", "4",
                 "--json"]) == 0  # finished: resumes to the end at once
    out, err = capsys.readouterr()
    summary = json.loads(out)
    assert summary["model"].endswith("run/model") and summary["parameters"] > 0 and "stage" in err
    assert main(["train", "nomethod", "--data", str(data), "--out", str(tmp_path / "x")]) == 2


def test_external_directions_hook(data):
    from equigrasp.models.directions import PromptedDirections

    def pointso_like(points, prompt):  # an equivariant stand-in: the offset of one point per prompt
        index = {"forward": 0, "top": 1, "handle": 2}[prompt]
        return points[:, index] - points.mean(1)

    model = fitted(data, directions="external")
    with pytest.raises(InvalidInputError, match="use_directions"):
        model.loss(batch_of(data, "rotation"))
    model.use_directions(PromptedDirections(pointso_like))
    loss, logs = model.loss(batch_of(data, "rotation"))
    assert torch.isfinite(loss) and "loss/directions" not in logs
    grasps = model.sample(cloud_of(data), 4, generator=torch.Generator().manual_seed(0))
    assert grasps.rotation.shape == (4, 3, 3)
    with pytest.raises(InvalidInputError, match="expected"):
        PromptedDirections(lambda points, prompt: points[:, :2, 0])(torch.randn(2, 8, 3))
    with pytest.raises(InvalidInputError, match="directions='external'"):
        fitted(data).use_directions(PromptedDirections(pointso_like))


def test_train_command_runs_as_two_process_ddp(data, tmp_path):
    import os
    import subprocess
    import sys

    (tmp_path / "tiny.json").write_text(json.dumps(TINY))
    env = dict(os.environ, OMP_NUM_THREADS="1")
    run = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port",
                          "29519", "-m", "equigrasp.cli", "train", "geodexgrasp", "--data", str(data), "--out",
                          str(tmp_path / "run"), "--config", str(tmp_path / "tiny.json"), "--steps-rotation", "2",
                          "--steps-pose", "2", "--batch-size", "2", "--log-every", "1", "--threads", "1"],
                         capture_output=True, text=True, timeout=300, env=env)
    assert run.returncode == 0, run.stderr[-3000:]
    assert [s for s, _ in read_log(tmp_path / "run" / "pose" / "log.csv")["loss"]] == [1, 2]
    GeoDexGrasp.from_pretrained(tmp_path / "run" / "model")


@pytest.mark.parametrize("prediction", ["sample", "v_prediction"])
def test_prediction_kinds_and_a_schedule_that_reaches_noise_train_and_sample(data, prediction):
    changes = dict(schedule={"kind": "cosine"}, prediction=prediction, timestep_spacing="trailing")
    model = fitted(data, **changes)
    loss, logs = model.loss(batch_of(data, "pose"))
    assert torch.isfinite(loss) and logs["loss/noise"] > 0
    grasps = model.sample(cloud_of(data), 4, generator=torch.Generator().manual_seed(0))
    assert torch.isfinite(grasps.translation).all() and torch.isfinite(grasps.joints).all()
    with pytest.raises(InvalidInputError, match="prediction must be one of"):
        tiny(prediction="x0")
    with pytest.raises(InvalidInputError, match="timestep_spacing must be one of"):
        tiny(timestep_spacing="middle")


def test_given_rotations_and_translations_are_kept_and_stay_equivariant(data):
    model = fitted(data)
    cloud = cloud_of(data)
    from equigrasp.geometry import random_rotation

    R = random_rotation(4, generator=torch.Generator().manual_seed(1))
    t = 0.05 * torch.randn(4, 3, generator=torch.Generator().manual_seed(2))
    a = model.sample(cloud, 4, generator=torch.Generator().manual_seed(3), rotation=R)
    torch.testing.assert_close(a.rotation, R, atol=1e-6, rtol=0)
    b = model.sample(cloud, 4, generator=torch.Generator().manual_seed(3), rotation=R, translation=t)
    torch.testing.assert_close(b.translation, t, atol=1e-5, rtol=0)
    assert not torch.allclose(a.translation, b.translation)
    # turning the cloud and the given rotations by Q turns the grasps by Q
    Q = random_rotation(1, generator=torch.Generator().manual_seed(4))[0]
    turned = torch.cat([cloud[:, :3] @ Q.T, cloud[:, 3:] @ Q.T], dim=1)
    c = model.sample(turned, 4, generator=torch.Generator().manual_seed(3), rotation=Q @ R)
    torch.testing.assert_close(c.translation, a.translation @ Q.T, atol=1e-4, rtol=0)
    torch.testing.assert_close(c.joints, a.joints, atol=1e-4, rtol=0)
    with pytest.raises(InvalidInputError, match="rotation must be a"):
        model.sample(cloud, 4, rotation=R[:2])
    with pytest.raises(InvalidInputError, match="rotation matrices"):
        model.sample(cloud, 4, rotation=2 * R)
    with pytest.raises(InvalidInputError, match="needs the given rotation"):
        model.sample(cloud, 4, translation=t)
