"""Test configuration: float64 everywhere, a non-interactive matplotlib backend, a compilation cache, two tiers.

The suite is compile-bound: many tests build programs that are identical to
ones another test (or another xdist worker, or a ``pendjax`` subprocess)
has compiled. JAX's persistent compilation cache, in one folder shared by the
workers and the subprocesses they start (``PENDJAX_COMPILATION_CACHE``),
compiles each of them once. The folder, ``.pytest_cache/pendjax-jax`` beside
the tests, is kept between runs, so the slow tier that ``.ci/run`` runs after
the quick one reuses the quick tier's programs (delete it to time a cold run;
``PENDJAX_TEST_NO_CACHE=1`` runs without it; ``PENDJAX_TEST_CACHE_DIR=DIR``
puts it elsewhere).

Two tiers: the README's test command (``python -m pytest tests``) runs the
quick tier, every test not marked ``slow``; ``python -m pytest tests -m slow``
runs the rest (whole studies, multi-process runs, every-default tunings on
users' plants, the large random sweeps against python-control). :data:`SLOW`
and :data:`SLOW_FILES` say which tests are in the slow tier (a test may
also carry ``@pytest.mark.slow`` itself).
"""

import os
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

_USE_CACHE = os.environ.get("PENDJAX_TEST_NO_CACHE", "") in ("", "0")
if _USE_CACHE:
    # The controlling process picks the folder; xdist workers and subprocesses inherit the variables.
    os.environ.setdefault(
        "PENDJAX_TEST_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".pytest_cache" / "pendjax-jax")
    )
    os.environ["PENDJAX_COMPILATION_CACHE"] = os.environ["PENDJAX_TEST_CACHE_DIR"]

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
if _USE_CACHE:
    from pendjax.compilation_cache import enable_compilation_cache  # noqa: E402

    enable_compilation_cache(os.environ["PENDJAX_TEST_CACHE_DIR"], min_compile_seconds=0.2)

import matplotlib  # noqa: E402

matplotlib.use("Agg")


#: Whole files in the slow tier: the studies end to end, and runs across several processes.
SLOW_FILES = {"tests/test_studies.py", "tests/test_distributed.py"}

#: Tests of the slow tier, by file and name (a parametrised test by its name: every case), grouped by why.
SLOW = {
    # Large sweeps against python-control and scipy (the quick tier checks the same synthesis on fewer systems).
    "tests/test_design.py": [
        "test_lqr_equals_python_control_on_200_random_systems",
        "test_dlqr_equals_python_control",
        "test_riccati_gradients_pass_check_grads",
        "test_lqr_and_dlqr_with_a_cross_weight_equal_python_control",
        "test_lqr_is_at_least_as_accurate_as_python_control_when_ill_conditioned",
        "test_place_gradients_with_respect_to_poles_pass_check_grads",
        "test_float32_without_x64_and_under_grad",
        "test_float32_lqr_and_dlqr_on_every_preset_match_float64",
    ],
    # Finite-difference gradients and smooth-to-hard limits of every controller: many programs each.
    "tests/test_controllers.py": [
        "test_controller_jits_vmaps_and_has_finite_difference_gradients",
        "test_smooth_modes_converge_to_hard_modes",
        "test_every_preset_runs_in_float32_close_to_float64",
    ],
    "tests/test_estimators.py": [
        # The aggregation objects against scipy over eight separately compiled gradients, and their compile
        # counts (the quick tier keeps a user's aggregation through the same door).
        "test_aggregations_match_numpy_over_separately_computed_gradients",
        "test_another_fraction_or_factor_compiles_nothing",
        "test_schedule_stages_and_the_history_records_them",
        "test_zeroth_order_estimate_points_along_the_analytic_gradient",
        "test_per_trajectory_gradients_average_to_the_batch_gradient",
        "test_clipping_bounds_the_pull_of_an_outlier_trajectory",
    ],
    "tests/test_robust.py": [
        "test_chunked_evaluation_of_a_million_rollouts_in_bounded_memory",
        "test_basin_of_the_000_design_agrees_with_scipy_at_sampled_points",
        "test_vmapped_monte_carlo_equals_a_python_loop_over_the_same_draws",
        "test_margin_is_the_recovering_interval_from_zero_not_an_island",
        "test_sampling_sweep_of_the_predictive_controller",
        "test_sharded_evaluation_equals_unsharded_with_4_host_devices",
    ],
    "tests/test_double_pendulum.py": [
        "test_linearisation_equals_the_hand_derivation_to_1e_8",
        "test_component_layout_equals_vmap_and_the_plant_validates_itself",
        "test_dynamics_and_energy_equal_the_lagrangian_derivation",
    ],
    "tests/test_hybrid.py": ["test_swing_up_family_smooth_converges_to_hard_with_the_sharpness"],
    "tests/test_sim.py": [
        "test_sharded_rollouts_and_gradients_equal_one_device_ones",
        "test_component_layout_gradient_equals_vmap_layout_gradient",
    ],
    "tests/test_family_saturation.py": [
        # Two tunings' programs counted (tests/test_compiles.py keeps the same claim for other values in the quick tier).
        "test_two_families_differing_only_in_their_limits_values_share_one_compiled_program",
        "test_every_family_builds_its_smooth_limit_of_the_chosen_kind_and_the_hard_clip_for_truth",
        "test_tuning_with_the_polynomial_limit_improves_the_hard_held_out_objective_on_a_users_plant",
        "test_the_polynomial_limit_gives_the_smooth_loss_gradient_of_central_differences_on_a_users_plant",
    ],
    "tests/test_search.py": [
        "test_search_ranks_candidates_as_separate_evaluations_do",
        "test_search_takes_a_users_plant_and_a_policy_family_with_a_function_leaf",
    ],
    "tests/test_diagnose.py": [
        "test_symmetric_poles_are_flagged_and_the_ordered_parametrisation_leaves_them",
        "test_a_cut_gradient_is_flagged_against_finite_differences",
    ],
    "tests/test_fastmath.py": ["test_smooth_kernel_derivatives_pass_check_grads_and_stay_positive"],
    "tests/test_metrics_io_cli.py": ["test_cli_robust_basin_and_montecarlo"],
    # Whole tuning runs: every default on a user's plant, reproduced claims of the README and the documents,
    # interrupted and resumed runs in subprocesses, optimisers that climb.
    "tests/test_trust.py": [
        "test_qube_lqr_weights_tuned_with_every_default_beat_their_start",
        "test_an_optimiser_that_climbs_returns_the_start_and_says_so",
        "test_diagnose_says_when_the_step_size_climbs",
        "test_first_step_search_shrinks_a_step_that_climbs",
        "test_objective_wraps_angles_and_its_smooth_gradient_matches_finite_differences",
        "test_a_run_stopped_for_divergences_stays_stopped_when_resumed",
        "test_keep_last_returns_the_last_iterate_even_when_it_is_worse",
    ],
    "tests/test_tune.py": [
        "test_000_lqr_tuning_beats_the_documents_best_poles",
        "test_robust_tuning_beats_nominal_tuning_on_held_out_perturbed_plants",
        "test_a_second_run_into_a_live_folder_is_refused_and_nothing_is_lost",
        "test_tuning_loss_gradient_matches_central_differences",
        "test_sigkill_mid_run_then_resume_gives_the_same_final_parameters",
    ],
    "tests/test_workbench.py": [
        "test_any_optax_transformation_runs_through_tune",
        "test_keep_best_returns_the_parameters_best_on_the_validation_draw",
        "test_a_user_plant_and_family_through_pendjax_tune_config_factories",
        "test_a_user_plant_and_family_tune_through_the_public_api",
    ],
    "tests/test_compiles.py": [
        "test_a_new_structure_is_a_new_program",
        "test_a_users_optimizer_object_is_compiled_once",
    ],
    "tests/test_zoo.py": ["test_quick_zoo_is_never_worse_than_the_start", "test_quick_zoo_table_and_figure"],
    # The README's longer examples (its robustness and import examples stay in the quick tier).
    "tests/test_readme.py": [
        "test_tuning_example_prints_what_the_readme_says",
        "test_neural_policy_example_prints_what_the_readme_says",
    ],
}


def pytest_collection_modifyitems(config, items):
    root = Path(__file__).resolve().parents[1]
    for item in items:
        path = Path(str(item.fspath)).resolve().relative_to(root).as_posix()
        name = item.name.split("[", 1)[0]
        if path in SLOW_FILES or name in SLOW.get(path, ()):
            item.add_marker(pytest.mark.slow)


def pytest_configure(config):
    root = Path(__file__).resolve().parents[1]
    unknown = [f for f in set(SLOW) | SLOW_FILES if not (root / f).exists()]
    if unknown:
        raise pytest.UsageError(f"conftest.SLOW names files that do not exist: {unknown}")
