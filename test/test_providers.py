"""onnxruntime execution providers: ``--providers`` (CLI) and the verifier's ``providers`` parameter.

This machine has no GPU: what is tested is the plumbing (the names reach onnxruntime's session, in
order, the CPU last) and the one-line errors naming what was asked and what is installed, through the
real CLI and a real verifier node (rclpy, private context, in-process executor). The expected
"available" list is onnxruntime's own, read here, not written down.
"""

from __future__ import annotations

import sys
from pathlib import Path

import onnxruntime as ort
import pytest
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter

from viewsel_ros.cli.main import main as cli_main
from viewsel_ros.errors import ConfigError
from viewsel_ros.nodes.verifier import VerifierNode
from viewsel_ros.sim.drawn.rig import default_views, write_drawn_bag
from viewsel_ros.vision.backbone import PROVIDERS, Backbone, parse_providers

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rigs import RosHarness  # noqa: E402

AVAILABLE = ort.get_available_providers()
GPU = [name for name in ("cuda", "tensorrt") if PROVIDERS[name] not in AVAILABLE]


def _not_available(where: str, asked: str, missing: list[str]) -> str:
    """The one line for providers that are not installed (the available list from onnxruntime itself)."""
    offered = ",".join(k for k, v in PROVIDERS.items() if v in AVAILABLE)
    what = ", ".join(f"{n} ({PROVIDERS[n]})" for n in missing)
    return (f"{where}: asked for {asked!r}, but {what} {'is' if len(missing) == 1 else 'are'} not available in "
            f"this onnxruntime (available: {', '.join(AVAILABLE)}) (fix: ask only for installed providers "
            f"({offered}), or install onnxruntime-gpu with the CUDA/TensorRT libraries it needs)")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    base = tmp_path_factory.mktemp("providers")
    config, _ = write_drawn_bag(base / "bag", trials=12, seed=5, views=default_views(n_rings=1, per_ring=2,
                                                                                       generic=False))
    config.save(base / "views.yaml")
    assert cli_main(["train", str(base / "bag"), "--views", str(base / "views.yaml"), "--out", str(base / "model"),
                     "--folds", "3", "--repeats", "1", "--cache", str(base / "cache"), "--providers", "cpu"]) == 0
    return base


# ----------------------------------------------------------------------------- the mapping
def test_names_map_to_onnxruntime_providers_in_order_with_the_cpu_last():
    everything = list(PROVIDERS.values())  # a machine where every provider is installed
    assert parse_providers("cpu", everything) == ["CPUExecutionProvider"]
    assert parse_providers("cuda", everything) == ["CUDAExecutionProvider", "CPUExecutionProvider"]
    assert parse_providers(" TensorRT , cuda ", everything) == [
        "TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider"]
    assert parse_providers("cpu,cuda", everything) == ["CUDAExecutionProvider", "CPUExecutionProvider"]
    assert parse_providers(["tensorrt", "cpu"], everything) == ["TensorrtExecutionProvider", "CPUExecutionProvider"]
    assert parse_providers("cpu") == ["CPUExecutionProvider"]  # this machine's onnxruntime


@pytest.mark.parametrize("text, problem", [
    ("", "--providers: no execution provider given (fix: use a comma list of cpu, cuda, tensorrt, e.g. cpu)"),
    ("gpu", "--providers: unknown execution provider 'gpu' in 'gpu' (fix: use a comma list of cpu, cuda, tensorrt "
            "in order of preference (installed here: {offered}))"),
    ("cpu,cpu", "--providers: a provider is named twice in 'cpu,cpu' (fix: name each provider once)"),
])
def test_bad_lists_are_one_line_errors(text, problem):
    offered = ",".join(k for k, v in PROVIDERS.items() if v in AVAILABLE)
    with pytest.raises(ConfigError) as err:
        parse_providers(text, where="--providers")
    assert err.value.one_line() == problem.format(offered=offered)


@pytest.mark.skipif(not GPU, reason="every GPU provider is installed here")
def test_a_provider_that_is_not_installed_names_what_is():
    name = GPU[0]
    with pytest.raises(ConfigError) as err:
        parse_providers(f"{name},cpu", where="--providers")
    assert err.value.one_line() == _not_available("--providers", f"{name},cpu", [name])
    with pytest.raises(ConfigError) as err:
        Backbone(providers=name)  # the backbone refuses it too, before loading anything
    assert err.value.one_line() == _not_available("providers", name, [name])


def test_the_session_runs_on_the_providers_asked_for():
    assert Backbone(providers="cpu").providers == ["CPUExecutionProvider"]


# ----------------------------------------------------------------------------- the CLI
@pytest.mark.skipif(not GPU, reason="every GPU provider is installed here")
@pytest.mark.parametrize("verb", ["evaluate", "train", "heatmap"])
def test_the_cli_refuses_a_missing_provider_with_one_line(trained, verb, capsys, tmp_path):
    bag, views = str(trained / "bag"), str(trained / "views.yaml")
    args = {"evaluate": ["evaluate", bag, "--views", views, "--report", str(tmp_path / "r.json")],
            "train": ["train", bag, "--views", views, "--out", str(tmp_path / "m")],
            "heatmap": ["heatmap", str(trained / "model"), bag, "--out", str(tmp_path / "h")]}[verb]
    asked = ",".join(GPU) + ",cpu"
    capsys.readouterr()
    assert cli_main([*args, "--providers", asked]) == 2
    err = capsys.readouterr().err
    assert err == "viewsel: error: " + _not_available("--providers", asked, GPU) + "\n"
    assert not (tmp_path / "r.json").exists() and not (tmp_path / "m").exists() and not (tmp_path / "h").exists()


def test_the_cli_runs_on_the_cpu_when_asked(trained, capsys, tmp_path):
    assert cli_main(["evaluate", str(trained / "bag"), "--views", str(trained / "views.yaml"), "--static-only",
                     "--folds", "3", "--repeats", "1", "--cache", str(trained / "cache"), "--providers", "CPU",
                     "--report", str(tmp_path / "r.json")]) == 0
    assert (tmp_path / "r.json").is_file()


# ----------------------------------------------------------------------------- the verifier node
@pytest.mark.skipif(not GPU, reason="every GPU provider is installed here")
def test_the_verifier_fails_to_configure_on_a_missing_provider_and_configures_on_the_cpu(trained):
    model = str(trained / "model")
    with RosHarness() as h:
        node = h.own(VerifierNode(context=h.context, parameter_overrides=[
            Parameter("model_dir", value=model), Parameter("providers", value=GPU[0]),
            Parameter("autostart", value=False)]))
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert node.lifecycle_state == "unconfigured" and node.model is None
        assert node.stats["last_transition_error"] == "configure failed: " + _not_available(
            "parameter 'providers'", GPU[0], [GPU[0]])
        # with autostart the node does not start, with the same line
        with pytest.raises(ConfigError) as err:
            VerifierNode(context=h.context, parameter_overrides=[
                Parameter("model_dir", value=model), Parameter("providers", value=GPU[0])])
        assert err.value.one_line() == _not_available("parameter 'providers'", GPU[0], [GPU[0]])
        cpu = h.own(VerifierNode(context=h.context, parameter_overrides=[
            Parameter("model_dir", value=model), Parameter("providers", value="cpu"),
            Parameter("autostart", value=False)]))
        assert cpu.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert cpu.lifecycle_state == "inactive"
        assert cpu.model.backbone.providers == ["CPUExecutionProvider"]
