"""Shared fixtures: the default model, a workspace sample, the library's mechanisms and their
pose error models, and one run of the demo are built once per session (per xdist worker)."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple, TypeVar

import numpy as np
import pytest

import prru_pin as pp
from prru_pin.library import load_mechanism

_V = TypeVar("_V")


class Lazy(dict[str, _V]):
    """A mapping that builds a missing entry on first use (``build(key)``) and keeps it."""

    def __init__(self, build: Callable[[str], _V]) -> None:
        super().__init__()
        self._build = build

    def __missing__(self, key: str) -> _V:
        value = self[key] = self._build(key)
        return value


@pytest.fixture(scope="session")
def clm() -> pp.ClosedLoopModel:
    """The shipped 3-PRRU (read-only: tests never mutate it)."""
    return pp.load_model()


#: The library's mechanisms by name, each loaded once per process on first use (read-only:
#: tests never mutate them), by test modules at collection (``conftest.LIBRARY_MODELS``) and by
#: tests (the ``library`` fixture). Shared so that what the library caches per model instance is
#: computed once: a redundant closure system's error model (the Delta's: ~6 s per kind).
LIBRARY_MODELS: dict[str, pp.ClosedLoopModel] = Lazy(load_mechanism)


@pytest.fixture(scope="session")
def library() -> dict[str, pp.ClosedLoopModel]:
    """The library's mechanisms by name (:data:`LIBRARY_MODELS`)."""
    return LIBRARY_MODELS


@pytest.fixture(scope="session")
def library_ems(library: dict[str, pp.ClosedLoopModel]) -> dict[str, pp.ErrorModel]:
    """Pose error models of the library's mechanisms by name, each built on first use."""
    return Lazy(lambda name: pp.build_error_model(library[name]))


@pytest.fixture(scope="session")
def workspace(clm) -> pp.WorkspaceSamples:
    """60 assembled configurations over the full actuator range (seeded)."""
    return pp.sample_workspace(clm, 60, seed=7, half_range=0.1)


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


class DemoRun(NamedTuple):
    """One ``prru-pin demo --trials 0`` at the default sizes: exit code, printout, its folder."""

    rc: int
    out: str
    err: str
    folder: Path


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory) -> DemoRun:
    """``prru-pin demo --out <tmp> --trials 0`` through the CLI, once (~10 s): the docs' quoted
    tables and the CLI smoke test read the same run."""
    from prru_pin.cli import main

    folder = tmp_path_factory.mktemp("demo") / "demo"
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["demo", "--out", str(folder), "--trials", "0"])
    return DemoRun(rc, out.getvalue(), err.getvalue(), folder)


#: The suite's markers, registered here (pyproject.toml's pytest table is not this file's).
MARKERS = {
    "slow": "takes seconds (measured with --durations); `make test-fast` deselects it",
    "browser": "opens the HTML report in headless Chromium (/usr/bin/chromium, playwright)",
    "cluster": "starts a Dask cluster (the cluster extra)",
}
#: Measured on 2026-12-22: every test's time from `pytest -v -p no:randomly` with time stamps, on
#: the shared 2-core machine while others ran (several times slower than a quiet one). Test
#: modules whose every test but their FAST_TESTS is slow: most of their tests run a calibration or
#: the command line, or read a module fixture that costs seconds (a demo run, studies, zoo rows, a
#: docs build).
SLOW_MODULES = frozenset(
    {
        "test_accuracy.py",
        "test_bags.py",
        "test_benchmark.py",
        "test_boundary.py",
        "test_calibration.py",
        "test_cli.py",
        "test_demo.py",
        "test_docs.py",
        "test_examples.py",
        "test_gauge.py",
        "test_html_report.py",
        "test_identify.py",
        "test_real_data.py",
        "test_studies.py",
        "test_thirdparty.py",
        "test_zoo.py",
    }
)
#: Tests of the slow modules kept in the fast set: no fixture that calibrates, runs the demo or a
#: zoo row, each under 0.1 s of CPU (2026-12-22), so every module but four keeps some
#: (test_accuracy, test_demo, test_gauge, test_real_data: each test there reads a calibration or
#: the demo).
FAST_TESTS: dict[str, frozenset[str]] = {
    "test_bags.py": frozenset(
        {
            "test_not_a_bag",
        }
    ),
    "test_benchmark.py": frozenset(
        {
            "test_peer_environment_status_is_read_from_its_stamp_or_its_failure",
            "test_row_statistics_and_ratio",
            "test_target_file_round_trips_arrays_and_refuses_another_format",
            "test_targets_pass_at_their_limit_and_fail_beyond_with_the_factor",
        }
    ),
    "test_boundary.py": frozenset(
        {
            "test_an_unknown_name_is_an_attribute_error",
            "test_debug_prints_the_traceback_above_the_line",
            "test_every_public_name_resolves",
            "test_system_exit_and_other_base_exceptions_pass_through",
            "test_the_lazy_table_the_type_checking_imports_and_all_agree",
            "test_write_outputs_restores_the_callers_handlers",
        }
    ),
    "test_calibration.py": frozenset(
        {
            "test_calibrate_conventional_says_it_is_the_prru_limb_model_first",
            "test_register_points_recovers_a_known_transform",
        }
    ),
    "test_cli.py": frozenset(
        {
            "test_argparse_rejects_non_number",
            "test_calibrate_help_states_the_defaults",
            "test_demo_refuses_model_options_it_would_ignore",
            "test_info_of_a_serial_arm_has_no_closure_lines",
            "test_params_with_a_plain_urdf_is_refused",
            "test_untyped_closing_pair_is_one_line",
        }
    ),
    "test_docs.py": frozenset(
        {
            "test_named_source_files_exist",
            "test_quoted_source_is_the_package_source",
            "test_the_guide_has_its_python_blocks",
            "test_the_layer_table_is_the_contract",
        }
    ),
    "test_examples.py": frozenset(
        {
            "test_every_example_is_tested",
            "test_forward_kinematics",
        }
    ),
    "test_html_report.py": frozenset(
        {
            "test_missing_plotly_names_the_extra",
        }
    ),
    "test_identify.py": frozenset(
        {
            "test_reflection_takes_a_column_to_its_norm",
            "test_row_blocks_cover_the_rows_once",
        }
    ),
    "test_studies.py": frozenset(
        {
            "test_a_backend_name_is_not_taken_silently",
            "test_inprocess_backend_runs_in_this_process",
            "test_missing_distributed_names_the_extra",
            "test_seeds_and_design",
            "test_the_cross_process_comparison_can_fail",
        }
    ),
    "test_thirdparty.py": frozenset(
        {
            "test_unknown_names_list_the_third_party_rows",
        }
    ),
    "test_zoo.py": frozenset(
        {
            "test_gap_is_marked_in_the_table",
            "test_the_admissible_mode_is_checked",
            "test_unknown_robot_is_refused",
        }
    ),
}
#: Slow tests of the other modules, 1 s or more there (all of a test's parameters together), or
#: 0.5 s in a second, quieter run of the fast set (`--durations=0`: some had a module fixture that
#: deselecting the slow ones had moved to them), or 0.3 s of CPU (process and children) in a
#: third run (2026-12-22, the library's mechanisms shared: the CPU seconds do not grow with the
#: machine's load as wall times do): module -> test function names, or ``name[id]`` for one
#: parametrisation (the Delta's: its error model alone costs ~6 s of CPU, once per process).
SLOW_TESTS: dict[str, frozenset[str]] = {
    "test_aliases.py": frozenset(
        {
            "test_fresh_interpreter[export]",
            "test_rewrite_a_copy_of_the_tree",
        }
    ),
    "test_conventional.py": frozenset(
        {
            "test_actuator_only_fit_cannot_see_the_limb_planes",
            "test_general_errors_leave_a_floor",
            "test_pose_formats_agree",
            "test_self_identification",
            "test_self_identification_all_perturbed",
            "test_standard_deviations_scale_with_the_residual",
        }
    ),
    "test_diagnostics.py": frozenset(
        {
            "test_a_clean_17_pose_calibration_flags_no_row_and_a_ten_std_error_is_flagged",
            "test_marker_noise_of_equal_markers_keeps_the_pooled_one",
        }
    ),
    "test_error_model.py": frozenset(
        {
            "test_admissibility_has_a_finite_check",
            "test_auto_takes_the_subspace_only_where_the_components_miss",
            "test_calibration_with_the_subspace_reaches_the_noise",
            "test_coupled_jacobian_matches_finite_differences",
            "test_coupled_parameters_close_the_loops",
            "test_coupled_parameters_drive_their_pivot",
            "test_hinge_closure_jacobian_matches_finite_differences",
            "test_jacobian_matches_finite_differences_of_forward_kinematics",
            "test_marker_points_jacobian_matches_finite_differences",
            "test_the_auto_model_sees_every_closed_error",
            "test_the_subspace_finds_the_rotations_about_the_centre",
            "test_the_subspace_is_built_once_per_model",
        }
    ),
    "test_export.py": frozenset(
        {
            "test_the_overlay_of_a_robot_with_its_own_params_needs_its_xacro_args",
        }
    ),
    "test_hazards.py": frozenset(
        {
            "test_hazard",
        }
    ),
    "test_identifiability.py": frozenset(
        {
            "test_a_near_spherical_cluster_is_no_cluster",
            "test_agreement_needs_no_explanation",
            "test_an_uncovered_symmetry_is_reported_not_hidden",
            "test_analytic_count_is_the_numerical_rank",
            "test_analytic_directions_are_exactly_null_everywhere",
            "test_check_identifiable_accepts_the_workspace",
            "test_check_identifiable_rejects_poor_pose_sets",
            "test_check_identifiable_rejects_the_full_parameter_set",
            "test_check_identifiable_treats_rounding_level_columns_as_zero",
            "test_expand_and_project_are_consistent",
            "test_few_poses_disagreement_is_the_poses",
            "test_identification_near_parallel",
            "test_identification_near_parallel_nominal_exactly_parallel_truth",
            "test_identification_with_minimal_parameters_is_complete",
            "test_identification_without_one_minimal_parameter_fails",
            "test_minimal_count_is_the_formula",
            "test_position_measurement_counts",
            "test_rank_study_names_the_directions_too_few_poses_cannot_see",
            "test_rank_study_near_parallel",
            "test_rank_study_pose",
            "test_rank_study_position_full_range",
            "test_rank_study_position_small_box_is_ill_conditioned_not_deficient",
            "test_report_matches_cli_payload[3-PRRU]",
            "test_report_matches_cli_payload[3-RUU-position]",
            "test_spherical_cluster_is_derived",
            "test_step1_removes_the_components_commuting_with_the_joint",
            "test_step2_removes_one_parameter_per_passive_joint",
            "test_step3_directions_are_not_trivially_null",
            "test_table_says_which_step_removed_each_parameter",
            "test_the_clusters_of_a_u_p_s_leg",
            "test_two_step_set_of_a_prs_disagrees_with_the_data",
            "test_two_steps_give_the_formula",
            "test_uncovered_mechanism_disagreement_is_the_architecture",
        }
    ),
    "test_io.py": frozenset(
        {
            "test_csv_line_of_the_longest_length_is_read",
        }
    ),
    "test_kernel.py": frozenset(
        {
            "test_every_closed_mechanism_gets_the_compiled_solver",
            "test_local_twist_jacobian_matches_pinocchio_regressors[Delta]",
            "test_perturbed_models_solve_as_in_python[Delta]",
            "test_residual_matches_pinocchio",
        }
    ),
    "test_kinematics.py": frozenset(
        {
            "test_batch_rows_in_any_order_are_the_rows_solved_alone",
            "test_ik_fk_round_trip_over_workspace",
            "test_serial_arm_ik_from_home_reaches_every_reachable_target",
            "test_tree_fk_matches_product_of_exponentials",
        }
    ),
    "test_library.py": frozenset(
        {
            "test_loads_with_its_declarations",
        }
    ),
    "test_loading.py": frozenset(
        {
            "test_a_killed_loader_leaves_no_xacro_evaluation_running",
            "test_a_xacro_that_does_not_end_is_stopped_by_the_time_bound",
        }
    ),
    "test_mjcf.py": frozenset(
        {
            "test_sixbar_calibrates_and_exports",
        }
    ),
    "test_mjcf_export.py": frozenset(
        {
            "test_mujoco_equalities_hold_at_the_models_configurations[Delta-calibrated]",
            "test_reload_reproduces_the_forward_kinematics[Delta-calibrated]",
        }
    ),
    "test_markers.py": frozenset(
        {
            "test_every_listed_parametrisation_is_collected",
        }
    ),
    "test_mocap.py": frozenset(
        {
            "test_imported_c3d_calibrates_as_well_as_the_simulated_csv",
        }
    ),
    "test_onshape.py": frozenset(
        {
            "test_rusr_calibrates_to_the_noise_floor",
        }
    ),
    "test_readme.py": frozenset(
        {
            "test_readme_snippet_runs",
        }
    ),
    "test_reduction.py": frozenset(
        {
            "test_library_mechanisms_are_unchanged",
            "test_tiago_export_is_the_published_file",
        }
    ),
    "test_reflectors.py": frozenset(
        {
            "test_a_noisier_marker_gets_its_own_noise",
            "test_calibration_reaches_the_noise_floor",
            "test_csv_round_trip_calibrates_with_or_without_the_points",
            "test_equal_markers_keep_the_pooled_noise",
            "test_given_marker_noise_weighs_each_marker",
            "test_model_selection_weighs_each_marker_with_its_noise",
            "test_poses_from_reflectors_with_their_noise",
            "test_predicted_accuracy_of_unknown_points_is_the_markers",
            "test_unknown_points_calibrate_as_well_as_known_ones",
            "test_unknown_points_count_as_three_each",
        }
    ),
    "test_repair.py": frozenset(
        {
            "test_repair_closes_the_loops_within_the_rounding",
        }
    ),
    "test_sdf.py": frozenset(
        {
            "test_cassie_leg_forward_kinematics_is_independently_confirmed",
            "test_cassie_leg_identifiability_study_runs",
        }
    ),
    "test_selection.py": frozenset(
        {
            "test_a_camera_mounted_50_mrad_off_calibrates_with_the_defaults",
            "test_a_given_prior_strength_only",
            "test_few_noisy_poses_keep_a_smaller_model_no_worse_than_the_registration",
            "test_many_poses_at_the_tracker_noise_keep_the_full_model",
            "test_many_poses_choose_on_a_seeded_subsample_and_fit_all",
            "test_placement_errors_wider_than_the_prior_choose_a_wider_prior",
            "test_selection_report_is_plain_data",
        }
    ),
}
#: Tests that drive a browser: every test of the module that asks for its browser fixture
#: (module -> fixture name).
BROWSER_FIXTURES = {"test_html_report.py": "opened"}
#: Tests that start a Dask cluster.
CLUSTER_TESTS: dict[str, frozenset[str]] = {
    "test_studies.py": frozenset(
        {
            "test_dask_cluster_gives_the_same_csv",
            "test_dask_without_a_scheduler_starts_a_local_cluster",
        }
    ),
}


def pytest_configure(config: pytest.Config) -> None:
    for name, text in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {text}")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark tests by module and name, so the test files need no decorators for it."""
    for item in items:
        module = item.path.name
        # a parametrised test's function name, without its [ids] (item.name has them)
        name = getattr(item, "originalname", item.name)
        slow = SLOW_TESTS.get(module, frozenset())
        whole = module in SLOW_MODULES and name not in FAST_TESTS.get(module, ())
        if whole or name in slow or item.name in slow:
            item.add_marker(pytest.mark.slow)
        if BROWSER_FIXTURES.get(module) in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.browser)
        if name in CLUSTER_TESTS.get(module, ()):
            item.add_marker(pytest.mark.cluster)
