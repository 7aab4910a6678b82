# pmp: build, test, reproduce the paper's figures, benchmark.
CARGO ?= cargo
PMP = target/release/pmp

.PHONY: all build run test lint figures bench docs-images clean

all: build

build:
	$(CARGO) build --release

# The default experiment: the via-point PMP learned with noise (Figure 4B, Table 1).
run: build
	$(PMP) train --config experiments/fig4b_pmp_noise.toml --out results/train-via-point-pmp

test:
	$(CARGO) test --release

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --release --all-targets -- -D warnings

# Every via-point figure and table of the paper this version reproduces, into results/.
# Each summary.json holds the paper's figures beside ours under "paper".
figures: build
	$(PMP) evaluate --config experiments/fig3_pmp_optimal.toml
	$(PMP) train --config experiments/fig4a_pmp_no_noise.toml
	$(PMP) train --config experiments/fig4b_pmp_noise.toml
	$(PMP) evaluate --config experiments/best_pmp_1000.toml
	$(PMP) plan --policy optimal --out results/plan-optimal

bench:
	$(CARGO) bench --bench engine

# The README's pictures, regenerated from the code as it is.
docs-images: figures
	mkdir -p docs/img
	cp results/fig3-pmp-optimal/trajectories.png docs/img/evaluate_trajectories.png
	cp results/fig3-pmp-optimal/variance.png docs/img/evaluate_variance.png
	cp results/fig4b-pmp-noise/learning_curve.png docs/img/train_learning_curve.png
	cp results/plan-optimal/trajectory.png docs/img/plan_trajectory.png

clean:
	$(CARGO) clean
	rm -rf results/*/
