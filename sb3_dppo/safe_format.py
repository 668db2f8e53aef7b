"""A pickle-free file format for trained SB3 models and their observation statistics: data, never code.

An SB3 ``.zip`` stores its spaces, schedules, policy class and other objects with cloudpickle, and
``VecNormalize.save`` writes a pickle, so loading either runs whatever code the file names. This format
holds the same model in two files:

- ``<stem>.safetensors``: every tensor (the ``state_dict`` of the policy and of its optimizer, SB3's
  ``_get_torch_save_params``), in the safetensors format;
- ``<stem>.json``: the algorithm, its hyperparameters and spaces, the optimizer's parameter groups, and the
  sha256 of the tensors file, so that a torn or mismatched pair is refused.

The observation statistics of a ``VecNormalize`` go to a JSON file of their own (:func:`save_normalization`).

Only data is read back. A class named in a file (the policy, its activation and extractor, the optimizer, a
schedule, a risk measure, the rollout buffer) must be one of :func:`safe_classes`: those of PyTorch, SB3 and this
package, or one registered with :func:`register_safe_class`. Loading imports no module that a file names: the
import path of a ``symmetry_augmentation`` is kept, and imported only with ``allow_imports=True`` (or replaced
through ``custom_objects``); a model loaded without it predicts, and its ``learn()`` says what is missing.

State that the format does not hold is listed in the JSON's ``not_saved`` and reset at load: the last
observations and episode buffers of the rollout in progress (which SB3's own load with an env discards too), and
any attribute of a type outside the format.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import json
import math
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import stable_baselines3
import torch as th
from gymnasium import spaces
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.save_util import recursive_getattr
from stable_baselines3.common.utils import check_for_correct_spaces
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

MODEL_FORMAT = "sb3_dppo.safe_model"
NORMALIZATION_FORMAT = "sb3_dppo.safe_normalization"
FORMAT_VERSION = 1
#: Model attributes of the rollout in progress: not saved, and reset at load (SB3's load with an env resets them).
ROLLOUT_STATE = ("_last_obs", "_last_original_obs", "_last_episode_starts", "ep_info_buffer", "ep_success_buffer")
#: Hyperparameters that hold an import path, imported at load only when asked.
IMPORT_PATH_FIELDS = ("symmetry_augmentation",)
#: VecNormalize attributes of the envs' current episodes: not saved, and reset at load.
NORMALIZATION_RUNTIME = ("venv", "class_attributes", "reset_infos", "_seeds", "_options", "old_obs", "old_reward", "returns")
#: What a VecNormalize file must hold.
NORMALIZATION_FIELDS = ("num_envs", "observation_space", "norm_obs", "norm_reward", "obs_rms", "ret_rms", "clip_obs",
                        "clip_reward", "gamma", "epsilon")  # fmt: skip

#: The modules whose classes of these bases are safe to name in a file.
_SAFE_MODULES: dict[str, tuple[str, ...]] = {
    "torch.nn": ("torch.nn.Module",),
    "torch.optim": ("torch.optim.Optimizer",),
    "stable_baselines3": ("stable_baselines3.common.base_class.BaseAlgorithm",),
    "stable_baselines3.common.torch_layers": ("stable_baselines3.common.torch_layers.BaseFeaturesExtractor",),
    "stable_baselines3.common.policies": ("stable_baselines3.common.policies.BasePolicy",),
    "stable_baselines3.common.buffers": ("stable_baselines3.common.buffers.BaseBuffer",),
    "stable_baselines3.common.utils": ("builtins.object",),  # SB3's schedules
    "stable_baselines3.common.running_mean_std": ("builtins.object",),
    "rl_zoo3.utils": ("rl_zoo3.utils.SimpleLinearSchedule",),
    "sb3_dppo": ("stable_baselines3.common.base_class.BaseAlgorithm",),
    "sb3_dppo.dppo.policies": ("stable_baselines3.common.policies.BasePolicy",),
    "sb3_dppo.common.activations": ("torch.nn.Module",),
    "sb3_dppo.common.buffers": ("stable_baselines3.common.buffers.BaseBuffer",),
    "sb3_dppo.common.risk_measures": ("sb3_dppo.common.risk_measures.DistortionRiskMeasure",),
}
_registered: dict[str, type] = {}
_safe_classes: dict[str, type] | None = None


class SafeFormatError(ValueError):
    """A file of the safe format that cannot be read: it names the file and the field."""


def class_name(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _named(path: str) -> Any:
    module, _, name = path.rpartition(".")
    return getattr(importlib.import_module(module), name)


def safe_classes() -> dict[str, type]:
    """The classes a file may name, by ``module.qualname``: those of :data:`_SAFE_MODULES` (modules fixed here,
    never named by a file) and those given to :func:`register_safe_class`."""
    global _safe_classes
    if _safe_classes is None:
        found: dict[str, type] = {}
        for module_name, base_names in _SAFE_MODULES.items():
            module = importlib.import_module(module_name)
            bases = tuple(_named(base) if not base.startswith("builtins.") else object for base in base_names)
            for value in vars(module).values():
                if (
                    isinstance(value, type)
                    and issubclass(value, bases)
                    and value.__module__.startswith(module_name.split(".")[0])
                ):
                    found[class_name(value)] = value
        _safe_classes = found
    return {**_safe_classes, **_registered}


def register_safe_class(cls: type) -> type:
    """Lets files of this format name ``cls`` (e.g. a custom features extractor); usable as a class decorator."""
    if not isinstance(cls, type):
        raise TypeError(f"register_safe_class({cls!r}): not a class")
    _registered[class_name(cls)] = cls
    return cls


# -- values <-> JSON ------------------------------------------------------------------------------------------------


class _NotInFormat(TypeError):
    pass


def _encode_float(value: float) -> Any:
    return value if math.isfinite(value) else {"__type__": "float", "value": repr(value)}


def _encode_array(array: np.ndarray) -> dict[str, Any]:
    if array.dtype.kind not in "biuf":
        raise _NotInFormat(f"an array of dtype {array.dtype}")
    flat = [_encode_float(x) if isinstance(x, float) else x for x in array.ravel().tolist()]
    return {"__type__": "ndarray", "dtype": array.dtype.str, "shape": list(array.shape), "data": flat}


def _encode_space(space: spaces.Space) -> dict[str, Any]:
    if isinstance(space, spaces.Box):
        return {
            "__type__": "Box",
            "low": _encode_array(space.low),
            "high": _encode_array(space.high),
            "dtype": space.dtype.str,
        }
    if isinstance(space, spaces.Discrete):
        return {"__type__": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, spaces.MultiDiscrete):
        return {"__type__": "MultiDiscrete", "nvec": _encode_array(space.nvec), "start": _encode_array(space.start)}
    if isinstance(space, spaces.MultiBinary):
        return {"__type__": "MultiBinary", "n": _encode(space.n)}
    if isinstance(space, spaces.Dict):
        return {"__type__": "Dict", "spaces": {key: _encode_space(value) for key, value in space.spaces.items()}}
    if isinstance(space, spaces.Tuple):
        return {"__type__": "Tuple", "spaces": [_encode_space(value) for value in space.spaces]}
    raise _NotInFormat(f"a {type(space).__name__} space")


def _encode(value: Any) -> Any:
    """A JSON value for ``value``; tagged dicts (``__type__``) for what JSON has no type for."""
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return _encode_float(value)
    if isinstance(value, np.generic):
        return _encode(value.item())
    if isinstance(value, np.ndarray):
        return _encode_array(value)
    if isinstance(value, list):
        return [_encode(item) for item in value]
    if isinstance(value, tuple):
        return {"__type__": "tuple", "items": [_encode(item) for item in value]}
    if isinstance(value, dict):
        if not all(isinstance(key, str) for key in value) or "__type__" in value:
            raise _NotInFormat("a dict with keys other than strings")
        return {key: _encode(item) for key, item in value.items()}
    if isinstance(value, spaces.Space):
        return _encode_space(value)
    if isinstance(value, type):
        if class_name(value) not in safe_classes():
            raise _NotInFormat(f"the class {class_name(value)} (see register_safe_class)")
        return {"__type__": "class", "name": class_name(value)}
    if inspect.isfunction(value):
        return {"__type__": "import_path", "path": f"{value.__module__}.{value.__qualname__}"}
    if class_name(type(value)) in safe_classes():  # a schedule, a risk measure, running statistics
        return {"__type__": "object", "class": class_name(type(value)), "state": _encode(vars(value))}
    raise _NotInFormat(f"a {type(value).__name__}")


def _decode(value: Any, where: str) -> Any:
    if isinstance(value, list):
        return [_decode(item, f"{where}[{index}]") for index, item in enumerate(value)]
    if not isinstance(value, dict):
        return value
    tag = value.get("__type__")
    if tag is None:
        return {key: _decode(item, f"{where}.{key}") for key, item in value.items()}
    try:
        return _decode_tagged(tag, value, where)
    except SafeFormatError:
        raise
    except (KeyError, TypeError, ValueError) as error:
        raise SafeFormatError(f"field {where!r} ({tag}): {type(error).__name__}: {error}") from error


def _decode_array(value: dict[str, Any]) -> np.ndarray:
    data = [float(x["value"]) if isinstance(x, dict) else x for x in value["data"]]
    return np.array(data, dtype=np.dtype(value["dtype"])).reshape(value["shape"])


def _decode_tagged(tag: str, value: dict[str, Any], where: str) -> Any:
    if tag == "float":
        return float(value["value"])
    if tag == "ndarray":
        return _decode_array(value)
    if tag == "tuple":
        return tuple(_decode(item, where) for item in value["items"])
    if tag == "Box":
        return spaces.Box(_decode_array(value["low"]), _decode_array(value["high"]), dtype=np.dtype(value["dtype"]))
    if tag == "Discrete":
        return spaces.Discrete(value["n"], start=value["start"])
    if tag == "MultiDiscrete":
        return spaces.MultiDiscrete(_decode_array(value["nvec"]), start=_decode_array(value["start"]))
    if tag == "MultiBinary":
        return spaces.MultiBinary(_decode(value["n"], where))
    if tag == "Dict":
        return spaces.Dict({key: _decode(item, f"{where}.{key}") for key, item in value["spaces"].items()})
    if tag == "Tuple":
        return spaces.Tuple([_decode(item, where) for item in value["spaces"]])
    if tag == "import_path":
        return str(value["path"])
    if tag in ("class", "object"):
        name = value["name"] if tag == "class" else value["class"]
        cls = safe_classes().get(name)
        if cls is None:
            raise SafeFormatError(
                f"field {where!r} names the class {name!r}, which is not one the safe format may load "
                "(sb3_dppo.safe_format.register_safe_class adds one you trust)"
            )
        if tag == "class":
            return cls
        instance = cls.__new__(cls)
        instance.__dict__.update(_decode(value["state"], f"{where}.state"))
        return instance
    raise SafeFormatError(f"field {where!r}: unknown type tag {tag!r}")


# -- files ----------------------------------------------------------------------------------------------------------


def model_files(stem: str | Path) -> tuple[Path, Path]:
    """The ``(<stem>.safetensors, <stem>.json)`` pair of a model saved at ``stem`` (a ``.zip`` path's stem too)."""
    stem = Path(stem)
    stem = stem.with_suffix("") if stem.suffix in (".zip", ".safetensors", ".json") else stem
    return stem.with_name(f"{stem.name}.safetensors"), stem.with_name(f"{stem.name}.json")


def has_model_files(stem: str | Path) -> bool:
    return all(path.is_file() for path in model_files(stem))


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _write_json(document: dict[str, Any], path: Path) -> None:
    path.write_text(json.dumps(document, indent=1, allow_nan=False))


def _read_json(path: Path, expected_format: str) -> dict[str, Any]:
    try:
        document = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise SafeFormatError(f"{path}: not readable as JSON: {error}") from error
    if not isinstance(document, dict) or document.get("format") != expected_format:
        raise SafeFormatError(f"{path}: field 'format' is not {expected_format!r}")
    if document.get("version") != FORMAT_VERSION:
        raise SafeFormatError(f"{path}: field 'version' is {document.get('version')!r}; this code reads {FORMAT_VERSION}")
    return document


def _field(document: dict[str, Any], name: str, path: Path, where: str = "") -> Any:
    if not isinstance(document, dict) or name not in document:
        raise SafeFormatError(f"{path}: missing field {f'{where}.{name}' if where else name!r}")
    return document[name]


def _model_data(model: BaseAlgorithm) -> tuple[dict[str, Any], dict[str, str], list[str], list[str]]:
    """What SB3's ``save`` writes in ``data`` (encoded), what it leaves out of this format, and the names of the
    state dicts and of the other tensors."""
    state_dict_names, variable_names = model._get_torch_save_params()
    excluded = set(model._excluded_save_params()) | {name.split(".")[0] for name in state_dict_names + variable_names}
    data, not_saved = {}, {}
    for key, value in model.__dict__.items():
        if key in excluded:
            continue
        if key in ROLLOUT_STATE:
            not_saved[key] = "the rollout in progress, reset at load"
            continue
        if key == "policy_kwargs":
            value = {name: item for name, item in value.items() if name != "device"}
        try:
            data[key] = _encode(value)
        except _NotInFormat as reason:
            not_saved[key] = f"holds {reason}"
    return data, not_saved, state_dict_names, variable_names


def save_model(
    model: BaseAlgorithm, stem: str | Path, write: Callable[[Callable[[str], None], Path], None] | None = None
) -> tuple[Path, Path]:
    """Writes ``model`` as ``<stem>.safetensors`` and ``<stem>.json``, the JSON last; ``write(save, path)`` writes
    each file (e.g. :func:`sb3_dppo.common.checkpoints.atomic_write`; default: in place). Returns the two paths."""
    tensors_path, json_path = model_files(stem)
    write = write or (lambda save, path: save(str(path)))
    data, not_saved, state_dict_names, variable_names = _model_data(model)
    tensors: dict[str, th.Tensor] = {}
    layout: dict[str, Any] = {}
    for name in state_dict_names:
        state = recursive_getattr(model, name).state_dict()
        if isinstance(recursive_getattr(model, name), th.optim.Optimizer):
            per_parameter = {}
            for index, fields in state["state"].items():
                per_parameter[str(index)] = {}
                for field, item in fields.items():
                    if isinstance(item, th.Tensor):
                        tensors[f"{name}/state/{index}/{field}"] = item
                        per_parameter[str(index)][field] = {"__type__": "tensor"}
                    else:
                        per_parameter[str(index)][field] = _encode(item)
            layout[name] = {"kind": "optimizer", "param_groups": _encode(state["param_groups"]), "state": per_parameter}
        else:
            tensors.update({f"{name}/{key}": tensor for key, tensor in state.items()})
            layout[name] = {"kind": "module", "keys": list(state)}
    for name in variable_names:
        tensors[f"variables/{name}"] = recursive_getattr(model, name)
    tensors = {key: tensor.detach().cpu().clone().contiguous() for key, tensor in tensors.items()}
    write(lambda path: save_file(tensors, path), tensors_path)
    document = {
        "format": MODEL_FORMAT,
        "version": FORMAT_VERSION,
        "algorithm": class_name(type(model)),
        "stable_baselines3": stable_baselines3.__version__,
        "data": data,
        "hyperparameters": [name for name in _required_hyperparameters(type(model), model) if name in data],
        "not_saved": not_saved,
        "state_dicts": layout,
        "variables": variable_names,
        "tensors": {"file": tensors_path.name, "sha256": _sha256(tensors_path)},
    }
    write(lambda path: _write_json(document, Path(path)), json_path)
    return tensors_path, json_path


def _read_tensors(path: Path, document: dict[str, Any], json_path: Path) -> dict[str, th.Tensor]:
    recorded = _field(_field(document, "tensors", json_path), "sha256", json_path, "tensors")
    if not path.is_file():
        raise SafeFormatError(f"{path}: missing; {json_path} names it")
    if _sha256(path) != recorded:
        raise SafeFormatError(f"{path}: does not match field 'tensors.sha256' of {json_path} (truncated, or of another save)")
    try:
        with safe_open(str(path), framework="pt") as file:
            return {key: file.get_tensor(key) for key in file.keys()}
    except (SafetensorError, OSError) as error:
        raise SafeFormatError(f"{path}: not a readable safetensors file: {error}") from error


def _take(tensors: dict[str, th.Tensor], key: str, like: th.Tensor | None, path: Path) -> th.Tensor:
    if key not in tensors:
        raise SafeFormatError(f"{path}: missing tensor {key!r}")
    tensor = tensors[key]
    if like is not None and tuple(tensor.shape) != tuple(like.shape):
        raise SafeFormatError(f"{path}: tensor {key!r} has shape {tuple(tensor.shape)}; the model's is {tuple(like.shape)}")
    return tensor


def _load_state_dicts(
    model: BaseAlgorithm, layout: dict[str, Any], tensors: dict[str, th.Tensor], paths: tuple[Path, Path]
) -> None:
    tensors_path, json_path = paths
    expected, _ = model._get_torch_save_params()
    if set(layout) != set(expected):
        raise SafeFormatError(f"{json_path}: field 'state_dicts' holds {sorted(layout)}; the model has {sorted(expected)}")
    for name in expected:
        target = recursive_getattr(model, name)
        entry = layout[name]
        if isinstance(target, th.optim.Optimizer):
            where = f"state_dicts.{name}"
            groups = _decode(_field(entry, "param_groups", json_path, where), f"{where}.param_groups")
            state = {}
            for index, fields in _field(entry, "state", json_path, where).items():
                parameter = _parameter(target, int(index), json_path, where)
                state[int(index)] = {
                    field: _take(
                        tensors, f"{name}/state/{index}/{field}", parameter if field != "step" else None, tensors_path
                    )
                    if isinstance(item, dict) and item.get("__type__") == "tensor"
                    else _decode(item, f"{where}.state.{index}.{field}")
                    for field, item in fields.items()
                }
            try:
                target.load_state_dict({"state": state, "param_groups": groups})
            except (ValueError, KeyError) as error:
                raise SafeFormatError(f"{json_path}: field {where!r} does not fit the model's optimizer: {error}") from error
        else:
            own = target.state_dict()
            keys = _field(entry, "keys", json_path, f"state_dicts.{name}")
            if set(keys) != set(own):
                raise SafeFormatError(
                    f"{json_path}: field 'state_dicts.{name}.keys' differs from the model's: "
                    f"missing {sorted(set(own) - set(keys))}, unexpected {sorted(set(keys) - set(own))}"
                )
            target.load_state_dict({key: _take(tensors, f"{name}/{key}", own[key], tensors_path) for key in own})


def _parameter(optimizer: th.optim.Optimizer, index: int, path: Path, where: str) -> th.Tensor:
    parameters = [p for group in optimizer.param_groups for p in group["params"]]
    if not 0 <= index < len(parameters):
        raise SafeFormatError(f"{path}: field '{where}.state.{index}': the optimizer has {len(parameters)} parameters")
    return parameters[index]


def _required_hyperparameters(cls: type[BaseAlgorithm], model: BaseAlgorithm) -> list[str]:
    """The arguments of ``cls``'s constructor that the model keeps as attributes of the same name. A file lists those
    it saved (``hyperparameters``), and each must be there; one that a later version adds takes its default."""
    names = inspect.signature(cls.__init__).parameters
    return [name for name in names if name not in ("self", "policy", "env", "device") and name in vars(model)]


def load_model(
    stem: str | Path,
    env: VecEnv | None = None,
    device: str | th.device = "cpu",
    custom_objects: dict[str, Any] | None = None,
    allow_imports: bool = False,
    algorithm: type[BaseAlgorithm] | None = None,
) -> BaseAlgorithm:
    """The model saved by :func:`save_model` at ``stem``, without unpickling anything.

    :param env: the env to go on training in (its spaces must match), or None to predict
    :param custom_objects: hyperparameters to use instead of the saved ones, as in SB3's ``load``
    :param allow_imports: import the module that a saved ``symmetry_augmentation`` path names (needed to train on)
    :param algorithm: the class to load as: the one the file names or a subclass of it (default: the one it names,
        among :func:`safe_classes`)
    """
    tensors_path, json_path = model_files(stem)
    document = _read_json(json_path, MODEL_FORMAT)
    name = _field(document, "algorithm", json_path)
    cls = safe_classes().get(name)
    if cls is None or not issubclass(cls, BaseAlgorithm):
        raise SafeFormatError(f"{json_path}: field 'algorithm' names {name!r}, not an algorithm the safe format loads")
    if algorithm is not None and issubclass(algorithm, cls):
        cls = algorithm  # e.g. sb3_dppo.PPO, which extends the SB3 PPO a file names
    elif algorithm is not None and not issubclass(cls, algorithm):
        raise SafeFormatError(f"{json_path}: field 'algorithm' is {name!r}, not a {class_name(algorithm)}")
    encoded = _field(document, "data", json_path)
    for required in ("policy_class", "observation_space", "action_space"):
        _field(encoded, required, json_path, "data")
    data = _decode(encoded, "data")
    data.update(custom_objects or {})
    tensors = _read_tensors(tensors_path, document, json_path)
    if env is not None:
        env = cls._wrap_env(env, data.get("verbose", 0))
        check_for_correct_spaces(env, data["observation_space"], data["action_space"])
        data["n_envs"] = env.num_envs
    model = cls(policy=data["policy_class"], env=env, device=device, _init_setup_model=False)  # type: ignore[call-arg]
    listed = _field(document, "hyperparameters", json_path)
    missing = [key for key in listed if key not in data]  # a newer version's arguments keep their defaults
    if missing:
        raise SafeFormatError(f"{json_path}: missing field {'data.' + missing[0]!r} (of {['data.' + m for m in missing]})")
    model.__dict__.update(data)
    model.__dict__.update(dict.fromkeys(ROLLOUT_STATE))
    held_back = {
        key: data[key]
        for key in IMPORT_PATH_FIELDS
        if isinstance(data.get(key), str) and not allow_imports and key not in (custom_objects or {})
    }
    model.__dict__.update(dict.fromkeys(held_back))
    model._setup_model()
    model.__dict__.update(held_back)  # recorded, not imported: learn() asks for it
    _load_state_dicts(model, _field(document, "state_dicts", json_path), tensors, (tensors_path, json_path))
    for variable in document.get("variables", []):
        recursive_getattr(model, variable).data.copy_(_take(tensors, f"variables/{variable}", None, tensors_path))
    lost = {key: reason for key, reason in document.get("not_saved", {}).items() if key not in ROLLOUT_STATE}
    if lost:
        warnings.warn(
            f"{json_path}: these attributes were not saved in the safe format and keep their defaults: {lost}", stacklevel=2
        )
    return model


# -- observation statistics -----------------------------------------------------------------------------------------


def save_normalization(vec_normalize: VecNormalize, path: str | Path) -> None:
    """Writes a VecNormalize's statistics and settings (not its envs' current episodes) as JSON."""
    state = {key: value for key, value in vars(vec_normalize).items() if key not in NORMALIZATION_RUNTIME}
    try:
        document = {"format": NORMALIZATION_FORMAT, "version": FORMAT_VERSION, "state": _encode(state)}
    except _NotInFormat as reason:
        raise TypeError(f"VecNormalize statistics hold {reason}, which the safe format cannot write") from reason
    _write_json(document, Path(path))


def load_normalization(path: str | Path) -> VecNormalize:
    """Statistics written by :func:`save_normalization`, frozen for inference (``training`` off), without a VecEnv:
    ``normalize_obs`` works on its own, and ``set_venv`` attaches one to train on."""
    path = Path(path)
    document = _read_json(path, NORMALIZATION_FORMAT)
    encoded = _field(document, "state", path)
    for name in NORMALIZATION_FIELDS:
        _field(encoded, name, path, "state")
    state = _decode(encoded, "state")
    n_envs = int(state["num_envs"])
    state.update(reset_infos=[{} for _ in range(n_envs)], _seeds=[None] * n_envs, _options=[{} for _ in range(n_envs)])
    state.update(old_obs=np.array([]), old_reward=np.array([]))
    vec_normalize = VecNormalize.__new__(VecNormalize)
    vec_normalize.__setstate__(state)
    vec_normalize.training = False
    return vec_normalize
