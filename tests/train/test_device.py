"""train.device / train.precision: parsing, refusals where CUDA is absent, the CPU path
unchanged, and policies loaded onto a device. CUDA itself: tests/nn/test_cuda.py."""

import copy

import numpy as np
import pytest
import torch

from flymimic.common.config import ConfigError
from flymimic.drone.policies.learned import LearnedPolicy, pixel_policy_model
from flymimic.flies.policies.learned import GaussianActor
from flymimic.flies.policies.loading import ActorOnDevice, actor_for
from flymimic.nn import build
from flymimic.nn.device import resolve_device
from flymimic.train import checkpoints, train
from flymimic.train.trainer import training_device

NO_CUDA = pytest.mark.skipif(torch.cuda.is_available(), reason="tells what happens without CUDA")
CPU = torch.device("cpu")


@pytest.mark.parametrize("name", ["auto", "cpu", "cuda", "cuda:0", "cuda:12"])
def test_device_names_are_read_from_a_config_and_flags(tiny_config, name):
    assert tiny_config(f"train.device={name}").train.device == name


@pytest.mark.parametrize("name", ["gpu", "cuda:x", "CPU", "cuda:-1", "cuda:0:1"])
def test_a_name_that_is_no_device_is_refused_naming_the_key(tiny_config, name):
    with pytest.raises(ConfigError, match=r"^train\.device: expected 'auto', 'cpu', 'cuda'"):
        tiny_config(f"train.device={name}")


def test_precision_is_fp32_or_bf16(tiny_config):
    assert tiny_config().train.precision == "fp32"
    with pytest.raises(ConfigError, match="train.precision"):
        tiny_config("train.precision=fp16")


def test_cpu_and_auto_without_a_gpu_resolve_to_the_cpu():
    assert resolve_device("cpu") == CPU
    assert resolve_device("auto") == (torch.device("cuda", 0) if torch.cuda.is_available() else CPU)


@NO_CUDA
@pytest.mark.parametrize("name", ["cuda", "cuda:1"])
def test_cuda_without_cuda_is_one_line_saying_why(name):
    with pytest.raises(ConfigError) as e:
        resolve_device(name, "train.device")
    message = str(e.value)
    assert message.startswith(
        f"train.device: {name} requested but torch.cuda.is_available() is False ("
    )
    assert torch.__version__ in message and "\n" not in message


@NO_CUDA
def test_training_on_cuda_without_cuda_is_refused_before_anything_is_written(tiny_config, tmp_path):
    with pytest.raises(ConfigError, match="train.device: cuda requested"):
        train(tiny_config("train.device=cuda"), tmp_path / "run")
    assert not (tmp_path / "run").exists()


@NO_CUDA
@pytest.mark.parametrize("device", ["cpu", "auto"])
def test_bf16_on_the_cpu_is_refused(tiny_config, device):
    config = tiny_config(f"train.device={device}", "train.precision=bf16")
    with pytest.raises(ConfigError, match=r"^train\.precision: bf16 needs CUDA, but .* on the cpu"):
        training_device(config.train)


@NO_CUDA
def test_auto_without_a_gpu_trains_exactly_as_cpu(tiny_config, tmp_path):
    cpu = train(tiny_config("train.steps=4"), tmp_path / "cpu")
    auto = train(tiny_config("train.steps=4", "train.device=auto"), tmp_path / "auto")
    assert [r["train_loss"] for r in cpu.history] == [r["train_loss"] for r in auto.history]


@NO_CUDA
def test_a_gpu_runs_rng_state_resumes_on_a_machine_without_one(tiny_config, tmp_path):
    result = train(tiny_config("train.steps=2"), tmp_path / "run")
    meta, tensors = checkpoints.load_training_state(result.run_dir / "checkpoints" / "last")
    tensors[f"{checkpoints.CUDA_RNG}0"] = torch.zeros(16, dtype=torch.uint8)
    checkpoints.set_rng_state(meta["rng"], tensors)  # the GPU's generator is skipped
    assert torch.equal(torch.get_rng_state(), tensors["rng/torch"])


def test_a_cpu_run_saves_no_gpu_generator(tiny_config, tmp_path):
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        pytest.skip("CUDA was used in this process: its generators are saved")
    result = train(tiny_config("train.steps=2"), tmp_path / "run")
    _, tensors = checkpoints.load_training_state(result.run_dir / "checkpoints" / "last")
    assert not any(k.startswith(checkpoints.CUDA_RNG) for k in tensors)


def test_a_drone_policy_on_the_cpu_flies_as_before():
    torch.manual_seed(0)
    model = pixel_policy_model("cfc", 72, 128, units=8)
    frames = np.random.default_rng(0).integers(0, 255, (3, 2, 72, 128, 3), dtype=np.uint8)
    default, on_cpu = LearnedPolicy(model), LearnedPolicy(model, device="cpu")
    for frame in frames:
        np.testing.assert_array_equal(default.act(frame, 0.1), on_cpu.act(frame, 0.1))
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="device: cuda requested"):
            LearnedPolicy(model, device="cuda")


def _gaussian_actor() -> GaussianActor:
    torch.manual_seed(0)
    return GaussianActor(build("gru", 151, 18, units=8).double())


def test_an_actor_on_a_device_hands_the_runner_cpu_tensors_and_the_same_likelihood():
    actor = _gaussian_actor()
    wrapped = ActorOnDevice(actor, CPU)
    x, y = torch.randn(3, 4, 151, dtype=torch.float64), torch.randn(3, 4, 9, dtype=torch.float64)
    observed = torch.ones(3, 4, dtype=torch.bool)
    torch.testing.assert_close(wrapped.log_prob(x, y, observed), actor.log_prob(x, y, observed))
    runs = []
    for _ in range(2):
        g = torch.Generator().manual_seed(5)
        state = wrapped.seed(x, y, observed, 2, g)
        runs.append(wrapped.act(x[:, 0].repeat_interleave(2, 0), state, g)[0])
    assert runs[0].device == CPU and runs[0].shape == (6, 9)
    torch.testing.assert_close(runs[0], runs[1], rtol=0, atol=0)  # a seed fixes the draws
    assert wrapped.name == actor.name and wrapped.exact == actor.exact


# ----------------------------------------------------------------------------- on a GPU
CUDA_ONLY = pytest.mark.skipif(
    not torch.cuda.is_available(), reason="needs a CUDA GPU (torch.cuda.is_available() is False)"
)
NO_DROPOUT = "model.hparams={units: 8, backbone_units: 8, backbone_layers: 1}"


@CUDA_ONLY
def test_training_on_cuda_follows_the_cpu_and_resumes_exactly(tiny_config, tmp_path):
    cpu = train(tiny_config(NO_DROPOUT, "train.steps=6"), tmp_path / "cpu")
    gpu = train(tiny_config(NO_DROPOUT, "train.steps=6", "train.device=cuda"), tmp_path / "gpu")
    losses = lambda r: torch.tensor([row["train_loss"] for row in r.history])  # noqa: E731
    torch.testing.assert_close(losses(gpu), losses(cpu), atol=1e-4, rtol=1e-4)
    split = tiny_config("train.steps=3", "train.device=cuda")
    train(split, tmp_path / "split")
    resumed = train(tiny_config("train.steps=6", "train.device=cuda"), tmp_path / "split", True)
    straight = train(tiny_config("train.steps=6", "train.device=cuda"), tmp_path / "straight")
    assert losses(resumed)[-1] == losses(straight)[-1]


@CUDA_ONLY
def test_a_cuda_checkpoint_loads_on_the_cpu_and_computes_the_same(tiny_config, tmp_path):
    result = train(tiny_config("train.steps=2", "train.device=cuda"), tmp_path / "run")
    on_cpu = checkpoints.load_trained(result.run_dir, map_location="cpu")
    on_gpu = checkpoints.load_trained(result.run_dir, map_location="cuda")
    assert next(on_cpu.parameters()).device == CPU
    x = torch.randn(2, 7, on_cpu.model.input_size)
    torch.testing.assert_close(on_gpu(x.cuda())[0].cpu(), on_cpu(x)[0], atol=1e-4, rtol=1e-4)


@CUDA_ONLY
def test_bf16_training_on_cuda_runs_with_float32_weights(tiny_config, tmp_path):
    config = tiny_config("train.steps=4", "train.device=cuda", "train.precision=bf16")
    result = train(config, tmp_path / "run")
    assert all(np.isfinite(row["train_loss"]) for row in result.history)
    model = checkpoints.load_trained(result.run_dir).model
    assert all(p.dtype == torch.float32 for p in model.parameters())


@CUDA_ONLY
def test_a_drone_policy_on_cuda_flies_as_on_the_cpu():
    torch.backends.cudnn.allow_tf32 = False  # compare at 1e-4, not TF32's 1e-3
    torch.manual_seed(0)
    model = pixel_policy_model("cfc", 72, 128, units=8)
    frames = np.random.default_rng(0).integers(0, 255, (3, 2, 72, 128, 3), dtype=np.uint8)
    cpu, gpu = LearnedPolicy(model), LearnedPolicy(copy.deepcopy(model), device="cuda")
    for frame in frames:
        np.testing.assert_allclose(gpu.act(frame, 0.1), cpu.act(frame, 0.1), atol=1e-4)


@CUDA_ONLY
def test_a_fly_actor_on_cuda_scores_as_on_the_cpu():
    actor = _gaussian_actor()
    gpu = actor_for(copy.deepcopy(actor.model), None, device="cuda")
    x, y = torch.randn(3, 4, 151, dtype=torch.float64), torch.randn(3, 4, 9, dtype=torch.float64)
    observed = torch.ones(3, 4, dtype=torch.bool)
    g = torch.Generator().manual_seed(0)
    torch.testing.assert_close(gpu.log_prob(x, y, observed), actor.log_prob(x, y, observed))
    state = gpu.seed(x, y, observed, 2, g)
    assert gpu.act(x[:, 0].repeat_interleave(2, 0), state, g)[0].device == CPU


@NO_CUDA
def test_the_flies_benchmark_refuses_cuda_without_cuda_before_it_starts(tmp_path, capsys):
    from flymimic.cli import main

    assert (
        main(
            [
                "flies",
                "benchmark",
                "--profile",
                "tiny",
                "--device",
                "cuda",
                "--out",
                str(tmp_path / "b"),
            ]
        )
        == 2
    )
    assert "device: cuda requested" in capsys.readouterr().err and not (tmp_path / "b").exists()
