# bev-energy — the README's commands.  `make demo` and `make test` do the set-up they need.
SHELL := /bin/bash
.DEFAULT_GOAL := help
.PHONY: help setup lint test demo bench validate validate-venv clean

FASTSIM_VENV := .venv-validate

help:
	@echo "make demo      run the pipeline over UDDS for the BMW i3 and record bags/demo/"
	@echo "make test      lint (ruff) and the whole test suite (pytest)"
	@echo "make lint      ruff check + ruff format --check (ruff.toml: ROS 2 style, 99 columns)"
	@echo "make setup     create .venv, install the pinned wheels, build ros2_ws (idempotent)"
	@echo "make bench     speed benchmarks (prints figures; FASTSim side by side in $(FASTSIM_VENV))"
	@echo "make validate  validation against the real BMW i3 trips (needs ../shared/data) and FASTSim"
	@echo "make clean     remove build output (.venv, $(FASTSIM_VENV), ros2_ws/build|install|log)"

setup:
	@bash scripts/setup.sh

lint: setup
	@.venv/bin/ruff check --quiet . && .venv/bin/ruff format --check --quiet . && echo 'lint: clean (ruff check, ruff format --check)'

test: lint
	@bash scripts/run_tests.sh $(PYTEST_ARGS)

demo: setup
	@source env.sh && bev run --cycle udds --vehicle bmw_i3_2014 --max-speed --out bags/demo --overwrite \
	  && bev report bags/demo --out bags/demo/report

# FASTSim 3 (validation/bench extra only) lives in its own venv: its pins stay out of the main set.
validate-venv: $(FASTSIM_VENV)/.ok
$(FASTSIM_VENV)/.ok: requirements-validate.txt requirements-base.txt
	@test -x $(FASTSIM_VENV)/bin/python || $$(command -v python3.11 || echo python3) -m venv $(FASTSIM_VENV)
	@$(FASTSIM_VENV)/bin/python -m pip install --quiet --disable-pip-version-check -r requirements-validate.txt
	@touch $@

bench: setup validate-venv
	@source env.sh && python bench/bench_core.py
	@PYTHONPATH=bev_energy_model $(FASTSIM_VENV)/bin/python validate/fastsim_compare.py
	@source env.sh && python bench/bench_ekf.py
	@source env.sh && python bench/bench_pipeline.py
	@source env.sh && python bench/bench_bag.py
	@source env.sh && python bench/bench_calibration.py
	@source env.sh && python bench/bench_route.py
	@source env.sh && python bench/bench_fleet.py

validate: setup validate-venv
	@source env.sh && python validate/validate_tum.py
	@source env.sh && python validate/validate_ekf.py
	@source env.sh && python validate/validate_forecast.py
	@source env.sh && python validate/validate_online.py
	@source env.sh && python validate/validate_route.py
	@PYTHONPATH=bev_energy_model $(FASTSIM_VENV)/bin/python validate/fastsim_compare.py

clean:
	rm -rf .venv $(FASTSIM_VENV) ros2_ws/build ros2_ws/install ros2_ws/log .pytest_cache
