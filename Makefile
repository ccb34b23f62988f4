# Two commands do everything: `make reproduce` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.lock-$(shell sha256sum environment.lock | cut -c1-16)
PROFILE ?= full
ONLY ?=
PYTEST_ARGS ?=
JUPYTER_ARGS ?=
# CPU kernel path (vlnrepro/cpu_kernels.py): native = each CPU's fastest kernels; avx2 = the common AVX2 path (issue 50).
CPU_KERNELS ?= native
KERNELS = $(PY) -m vlnrepro.cpu_kernels $(CPU_KERNELS)

.PHONY: reproduce smoke test venv lock bench clean-venv notebook lab

venv: $(STAMP)

$(STAMP): environment.lock pyproject.toml
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade "pip==24.3.1"
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q --no-deps -r environment.lock
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	$(PY) -m ipykernel install --sys-prefix --name vlnrepro --display-name "vlnrepro (.venv)" > /dev/null
	touch $(STAMP)

reproduce: venv
	$(KERNELS) $(PY) -m vlnrepro reproduce --profile $(PROFILE) $(if $(ONLY),--only $(ONLY),)

smoke: venv
	$(KERNELS) $(PY) -m vlnrepro reproduce --profile smoke $(if $(ONLY),--only $(ONLY),)

test: venv
	$(KERNELS) $(PY) -m pytest -q $(PYTEST_ARGS)

# Jupyter from the venv, rooted at the repo, new notebooks on the `vlnrepro` kernel (e.g. JUPYTER_ARGS=--no-browser).
notebook lab: venv
	$(VENV)/bin/jupyter $@ --ServerApp.root_dir="$(CURDIR)" --MappingKernelManager.default_kernel_name=vlnrepro $(JUPYTER_ARGS)

bench: venv
	for b in benchmarks/*.py; do $(PY) $$b --quick || exit 1; done

# Regenerate environment.lock from requirements.in in a fresh throw-away venv.
lock:
	rm -rf /tmp/vlnrepro-lock && $(PYTHON) -m venv /tmp/vlnrepro-lock
	/tmp/vlnrepro-lock/bin/pip install -q --upgrade "pip==24.3.1"
	/tmp/vlnrepro-lock/bin/pip install -q torch==2.13.0
	/tmp/vlnrepro-lock/bin/pip install -q -r requirements.in
	(echo "# Pinned, complete dependency set of vlnrepro (Python 3.11, CPU). Regenerate: make lock"; \
	 /tmp/vlnrepro-lock/bin/pip freeze --exclude-editable) > environment.lock

clean-venv:
	rm -rf $(VENV)
