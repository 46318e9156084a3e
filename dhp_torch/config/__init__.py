"""The configuration: where ``configs/`` is, the checks of a user's values, and the apps' error edge.

Every mistake a user can make in a config raises :class:`ConfigError` with one line that names the
key and says what is allowed, before any simulation or training starts.

Modules
-------
location
    :data:`CONFIG_DIR`, the ``configs/`` folder (package data in a wheel, beside the package in a checkout).
values
    The checks of one value: :func:`integer`, :func:`number`, :func:`one_of`, :func:`matrix`, …
trust
    What a config may build: ``_target_`` classes and plant functions (:func:`check_run_data`).
hydra_errors
    The apps' edge: one line and status 2 for a user's mistake (:func:`exit_on_config_error`).
resolvers
    ``${dirname:…}`` and ``${run_name:…}`` of the run and sweep folders.
settings
    One class per group a run takes as settings (``model``, ``trainer``, ``verify``, the ``analyze``
    app's): each key's default and one-line meaning beside the check of its value.
schema
    Every key of the ``train`` config with its default and its one-line meaning (its settings groups
    are the classes of ``settings``).
cli_help
    The apps' ``--help``: each group with its options (``${dhp_options:…}``).
"""

from __future__ import annotations

from dhp_torch.config import cli_help
from dhp_torch.config.hydra_errors import (
    ERROR_FILE,
    HYDRA_ONLY,
    OS_ERRORS,
    app_keys,
    exit_on_config_error,
    exit_on_hydra_error,
    hydra_error_line,
    key_homes,
    near_keys,
    os_error_line,
)
from dhp_torch.config.location import CONFIG_DIR, find_config_dir
from dhp_torch.config.resolvers import job_dirname, register_resolvers, run_name
from dhp_torch.config.trust import (
    CODE_KEYS,
    HYDRA_KEYS,
    OWN_FUNCTIONS,
    RUN_TARGETS,
    check_choices,
    check_code_name,
    check_run_data,
    instantiate_checked,
    moved_targets,
    own_classes,
    target_class,
)
from dhp_torch.config.values import (
    MEMORY_FRACTION,
    SEED_MAX,
    affordable,
    boolean,
    integer,
    matrix,
    number,
    one_of,
    physical_memory,
    positive_definite,
    random_seed,
    short_reason,
    vector,
)
from dhp_torch.core.errors import ConfigError

register_resolvers()

__all__ = [
    "CODE_KEYS",
    "CONFIG_DIR",
    "ERROR_FILE",
    "HYDRA_KEYS",
    "HYDRA_ONLY",
    "MEMORY_FRACTION",
    "OS_ERRORS",
    "OWN_FUNCTIONS",
    "RUN_TARGETS",
    "SEED_MAX",
    "ConfigError",
    "affordable",
    "app_keys",
    "boolean",
    "check_choices",
    "check_code_name",
    "check_run_data",
    "cli_help",
    "exit_on_config_error",
    "exit_on_hydra_error",
    "find_config_dir",
    "hydra_error_line",
    "instantiate_checked",
    "integer",
    "job_dirname",
    "key_homes",
    "matrix",
    "moved_targets",
    "near_keys",
    "number",
    "one_of",
    "os_error_line",
    "own_classes",
    "physical_memory",
    "positive_definite",
    "random_seed",
    "register_resolvers",
    "run_name",
    "short_reason",
    "target_class",
    "vector",
]
