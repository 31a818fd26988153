"""Identification: excitation, datasets and scaling, the NARX network, Levenberg-Marquardt and
the comparison models."""

from flexmpc.ident.config import TRAINING_MODES, NarxConfig
from flexmpc.ident.dataset import (
    COLUMNS,
    IdentData,
    collect,
    data_sha256,
    read_dataset,
    validate_frame,
    write_dataset,
)
from flexmpc.ident.evaluation import evaluate_narx, rmse_summary
from flexmpc.ident.excitation import PAPER_RANGES_V, pulse_train
from flexmpc.ident.identify import (
    IdentResult,
    excitation_data,
    identify_on_data,
    identify_on_plant,
    select_lags,
)
from flexmpc.ident.lm import LMResult, levenberg_marquardt, normal_equations_from_jacobian
from flexmpc.ident.narx import NarxNet
from flexmpc.ident.scaling import MinMaxScaler

__all__ = [
    "COLUMNS",
    "IdentData",
    "IdentResult",
    "LMResult",
    "MinMaxScaler",
    "NarxConfig",
    "NarxNet",
    "PAPER_RANGES_V",
    "TRAINING_MODES",
    "collect",
    "data_sha256",
    "evaluate_narx",
    "excitation_data",
    "identify_on_data",
    "identify_on_plant",
    "select_lags",
    "levenberg_marquardt",
    "normal_equations_from_jacobian",
    "pulse_train",
    "read_dataset",
    "rmse_summary",
    "validate_frame",
    "write_dataset",
]
