"""The experiment config: one typed dataclass of typed parts, loaded from TOML plus overrides.

`load_config('configs/cartpole_swingup.toml', ['mpo.batch_size=64'])` starts from the defaults
below, applies the file (which names only what differs), then the overrides. An unknown key or a
value of the wrong type is a ValueError that lists the valid keys.
"""
from __future__ import annotations

import ast
import dataclasses
import json
import os
from typing import Optional, Sequence

try:
  import tomllib
except ImportError:  # Python 3.10
  import tomli as tomllib

from bangbang_acme import agents, heads
from bangbang_acme.config import NetworkConfig, ReplayConfig
from bangbang_acme.environments.suite import EnvironmentOptions
from bangbang_acme.run_dir import atomic_write


class _Experiment:
  """The methods of `ExperimentConfig` (its fields are below it)."""

  def __post_init__(self):
    heads.parse(self.policy)
    self.agent_object  # raises on an unknown agent
    if self.actor_backend not in ("numpy", "jax"):
      raise ValueError(f"unknown actor_backend {self.actor_backend!r}; valid: numpy | jax")
    if (self.num_env_steps < 1 or self.eval_every < 1 or self.eval_episodes < 0
        or self.eval_sampled_episodes < 0):
      raise ValueError(
          "num_env_steps and eval_every must be >= 1, eval_episodes and eval_sampled_episodes "
          f">= 0; got {self.num_env_steps}, {self.eval_every}, {self.eval_episodes} and "
          f"{self.eval_sampled_episodes}")
    # Raises if the rate limiter's buffer is too small for the batch.
    self.replay.rate_limiter_buffer(self.agent_object.batch_size(self.agent_config))

  @property
  def head(self) -> heads.PolicyHead:
    return heads.parse(self.policy)

  @property
  def agent_object(self):
    """The `agents.base.Agent` this config trains."""
    return agents.get(self.agent)

  @property
  def agent_config(self):
    """The trained agent's section of this config (e.g. `config.mpo` for agent 'mpo')."""
    return getattr(self, self.agent)

  def to_dict(self) -> dict:
    return dataclasses.asdict(self)


_FIELDS = [
    ("task", "str", "cartpole:swingup"),
    ("agent", "str", agents.DEFAULT),    # mpo | sac
    ("policy", "str", "bang_bang"),      # a head name (heads.NAMES)
    ("seed", "int", 0),
    ("num_env_steps", "int", 200_000),   # agent steps (after action repeat)
    ("eval_every", "int", 10_000),       # env steps between evaluations
    ("eval_episodes", "int", 5),
    # Also evaluates the sampled (exploring) policy on this many episodes, beside the greedy
    # one: the evaluator logs sampled_return_mean / sampled_return_std. 0 = greedy only.
    ("eval_sampled_episodes", "int", 0),
    ("variable_update_period", "int", 100),  # actor steps between parameter pulls
    ("actor_backend", "str", "numpy"),   # numpy | jax: the actors' policy forward pass
    ("learner_log_seconds", "float", 1.0),  # learner metrics, rows and counts at most this often
    ("actor_niceness", "int", 0),        # distributed: actors' and evaluator's `nice` increment
    ("environment", "EnvironmentOptions", EnvironmentOptions()),
    ("network", "NetworkConfig", NetworkConfig()),
] + [(name, section.__name__, section()) for name, section in agents.config_sections().items()] + [
    ("replay", "ReplayConfig", ReplayConfig()),
]

# One typed dataclass: the fields above, with one section per agent (`agents.NAMES`), named
# after it ([mpo], [sac]); only the section of `agent` is used by a run.
ExperimentConfig = dataclasses.make_dataclass(
    "ExperimentConfig", [(name, kind, dataclasses.field(default=default))
                         for name, kind, default in _FIELDS],
    bases=(_Experiment,), frozen=True)
ExperimentConfig.__module__ = __name__  # (make_dataclass's `module` argument is Python 3.12's)


def _coerce(value, annotation, key):
  """value (from TOML or an override string) as the field's type, or a ValueError."""
  # Field annotations are strings (`from __future__ import annotations` in each config module).
  kind = {"int": int, "float": float, "bool": bool, "str": str, "tuple": tuple}.get(annotation)
  if kind is None:
    return value
  if kind is tuple and isinstance(value, list):
    return tuple(value)
  if kind is float and isinstance(value, int) and not isinstance(value, bool):
    return float(value)
  if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
    raise ValueError(f"config key {key!r} needs a {kind.__name__}, got {value!r}")
  return value


def _apply(instance, updates: dict, prefix: str = ""):
  fields = {f.name: f for f in dataclasses.fields(instance)}
  changes = {}
  for name, value in updates.items():
    key = prefix + name
    if name not in fields:
      raise ValueError(f"unknown config key {key!r}; valid keys here: "
                       f"{', '.join(prefix + n for n in fields)}")
    current = getattr(instance, name)
    if dataclasses.is_dataclass(current):
      if not isinstance(value, dict):
        raise ValueError(f"config key {key!r} is a section; set its keys, e.g. {key}.<name>")
      changes[name] = _apply(current, value, key + ".")
    else:
      changes[name] = _coerce(value, fields[name].type, key)
  return dataclasses.replace(instance, **changes)


def _parse_override(text: str) -> dict:
  key, sep, raw = text.partition("=")
  if not sep:
    raise ValueError(f"override {text!r} is not of the form key=value (e.g. mpo.batch_size=64)")
  if raw.strip() in ("true", "false"):  # TOML's booleans, as the config files spell them
    value = raw.strip() == "true"
  else:
    try:
      value = ast.literal_eval(raw)
    except (ValueError, SyntaxError):
      value = raw  # a bare string, e.g. task=walker:walk
  if isinstance(value, list):
    value = tuple(value)
  nested = value
  for part in reversed(key.strip().split(".")):
    nested = {part: nested}
  return nested


def config_from_dict(values: dict) -> ExperimentConfig:
  """The config saved as `<run_dir>/config.json` (or any dict of its keys), checked like TOML."""
  network = values.get("network")
  if isinstance(network, dict) and "clip_critic_actions" not in network:
    # Saved before the key existed (default True since): those runs trained without clipping.
    values = dict(values, network=dict(network, clip_critic_actions=False))
  return _apply(ExperimentConfig(), values)


def _read_file(path: str) -> dict:
  if os.path.isdir(path):
    raise ValueError(f"config {path!r} is a directory; pass a TOML file such as "
                     "configs/cartpole_swingup.toml (or a run's config.json)")
  try:
    with open(path, "rb") as f:
      if path.endswith(".json"):
        return json.load(f)
      return tomllib.load(f)
  except FileNotFoundError:
    raise ValueError(f"config file {path!r} does not exist; the task configs are in configs/")
  except tomllib.TOMLDecodeError as e:
    raise ValueError(f"config file {path!r} is not valid TOML: {e}") from None
  except json.JSONDecodeError as e:
    raise ValueError(f"config file {path!r} is not valid JSON: {e}") from None
  except OSError as e:
    raise ValueError(f"cannot read config file {path!r}: {e.strerror}") from None


def _configs_dir() -> str:
  """`configs/` of a checkout (or an editable install), else the copy an installed package
  carries as `bangbang_acme/configs` (setup.py's package data)."""
  here = os.path.dirname(os.path.abspath(__file__))
  checkout = os.path.join(os.path.dirname(here), "configs")
  return checkout if os.path.isdir(checkout) else os.path.join(here, "configs")


CONFIGS = _configs_dir()


def task_config_file(task: Optional[str]) -> Optional[str]:
  """`configs/<domain>_<task>.toml` for 'domain:task' if this checkout has one, else None."""
  if not task:
    return None
  path = os.path.join(CONFIGS, task.replace(":", "_") + ".toml")
  return path if os.path.exists(path) else None


def load_config(path=None, overrides: Sequence[str] = (),
                base: Optional[ExperimentConfig] = None, **fields) -> ExperimentConfig:
  """`base` (default: the defaults), then the TOML file(s) at `path` (one path or a list, later
  files overriding earlier ones; a `.json` file is read as a run's saved config), then
  `key=value` overrides, then keyword fields."""
  config = base or ExperimentConfig()
  paths = [path] if isinstance(path, str) else list(path or ())
  for one in paths:
    config = _apply(config, _read_file(one))
  for text in overrides:
    config = _apply(config, _parse_override(text))
  return _apply(config, fields)


def to_toml(config: ExperimentConfig) -> str:
  """The config as a TOML document that `load_config` reads back to the same config."""
  def value(v):
    if isinstance(v, bool):
      return "true" if v else "false"
    if isinstance(v, (list, tuple)):
      return "[" + ", ".join(value(x) for x in v) + "]"
    if isinstance(v, str):
      return json.dumps(v)
    return repr(v)

  def section(values: dict, name: str) -> list:
    lines = [f"[{name}]"] if name else []
    lines += [f"{k} = {value(v)}" for k, v in values.items() if not isinstance(v, dict)]
    for k, v in values.items():
      if isinstance(v, dict):
        lines += [""] + section(v, f"{name}.{k}" if name else k)
    return lines
  return "\n".join(section(config.to_dict(), "")) + "\n"


def _flat(values: dict, prefix: str = "") -> dict:
  flat = {}
  for key, value in values.items():
    if isinstance(value, dict):
      flat.update(_flat(value, prefix + key + "."))
    else:
      flat[prefix + key] = list(value) if isinstance(value, tuple) else value
  return flat


# Keys a resumed run may change: how long it runs and how often it is evaluated.
BUDGET_KEYS = ("num_env_steps", "eval_every", "eval_episodes")


def differences(a: ExperimentConfig, b: ExperimentConfig, ignore: Sequence[str] = ()) -> list:
  """['key: A -> B', ...] for each dotted key whose value differs, except those in `ignore`."""
  fa, fb = _flat(a.to_dict()), _flat(b.to_dict())
  return [f"{key}: {fa.get(key)!r} -> {fb.get(key)!r}" for key in sorted(set(fa) | set(fb))
          if key not in ignore and fa.get(key) != fb.get(key)]


def trains_the_same(a: ExperimentConfig, b: ExperimentConfig) -> bool:
  """Whether `a` and `b` train the same run: equal but for the sections of agents neither
  trains (an MPO run's [ppo] section holds defaults it never reads, and a later change of
  those defaults does not make it another run)."""
  unused = set(agents.NAMES) - {a.agent, b.agent}
  fa, fb = _flat(a.to_dict()), _flat(b.to_dict())
  return all(fa.get(key) == fb.get(key) for key in set(fa) | set(fb)
             if key.split(".", 1)[0] not in unused)


def save_config(config: ExperimentConfig, path: str):
  atomic_write(path, json.dumps(config.to_dict(), indent=2, sort_keys=True))

