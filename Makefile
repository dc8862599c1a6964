# flexdyn: install, demo, test. Every target installs what is missing first.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
DEBS := python3-dolfinx-real python3-petsc4py-real python3-slepc4py-real python3-gmsh \
        python3-meshio python3-scipy python3-matplotlib python3-pytest python3-hypothesis \
        python3-venv openmpi-bin xvfb libgl1 libxrender1 libopenblas0-serial \
        libegl1 libegl-mesa0 libgl1-mesa-dri python3-pil
PYTEST_ARGS ?=

.PHONY: install demo test bench clean

install: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml Makefile
	@missing=$$(for p in $(DEBS); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q "install ok installed" || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "apt: installing $$missing"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -q && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q $$missing; \
	fi
	@[ -x $(PY) ] || /usr/bin/python3 -m venv --system-site-packages $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check --no-build-isolation -e .
	$(PY) -m pip install -q --disable-pip-version-check pyvista || echo "warning: pyvista not installed (render disabled)"
	@touch $@
	@$(VENV)/bin/flexdyn --help > /dev/null && echo "flexdyn installed: $(VENV)/bin/flexdyn"

demo: install
	$(PY) demos/paper_two_plates/run_demo.py

test: install
	$(PY) -m pytest -q $(PYTEST_ARGS)

bench: install
	$(PY) bench/bench_modes.py
	$(PY) bench/bench_reduced.py

clean:
	rm -rf results meshes/*.msh .pytest_cache
