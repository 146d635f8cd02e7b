"""The vehicle parameters a node may set in place of its preset's: ``mass_kg``, ``c_rr``,
``c_d`` (each -1 = the preset's), declared once for every node that builds the vehicle chain
(model_node; arrival_node, whose calibration factors are relative to the model's vehicle).
Applied by :func:`bev_energy_model.core.chain.model_stage.vehicle_as_set`."""

from __future__ import annotations

from bev_energy_model.nodes.common import Param


def vehicle_override_params(what: str):
    """The three Params; ``what``: the node's use of them, for the descriptions."""
    return [
        Param(
            'mass_kg',
            -1.0,
            f"vehicle mass in place of the preset's mass_kg ({what}; e.g. the TUM test car as "
            "driven, 1370 kg, which bev import-tum's bags ask for); -1 = the preset's",
            'kg',
            lo=-1.0,
            hi=60000.0,
            validate=lambda v: (
                None
                if v == -1.0 or 200.0 <= v <= 60000.0
                else 'mass_kg must be -1 or in [200, 60000] kg'
            ),
            read_only=True,
        ),
        Param(
            'c_rr',
            -1.0,
            "rolling resistance coefficient in place of the preset's rolling_resistance "
            f'({what}; a setting to try: bev fleet sweep -p energy_model:c_rr:=0.008,0.010); '
            "-1 = the preset's",
            '1',
            lo=-1.0,
            hi=0.1,
            validate=lambda v: (
                None if v == -1.0 or 0.0 <= v <= 0.1 else 'c_rr must be -1 or in [0, 0.1]'
            ),
            read_only=True,
        ),
        Param(
            'c_d',
            -1.0,
            f"aerodynamic drag coefficient in place of the preset's drag_coefficient ({what}); "
            "-1 = the preset's",
            '1',
            lo=-1.0,
            hi=2.0,
            validate=lambda v: (
                None if v == -1.0 or 0.0 < v <= 2.0 else 'c_d must be -1 or in (0, 2]'
            ),
            read_only=True,
        ),
    ]
