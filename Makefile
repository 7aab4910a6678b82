# pmp: build, test, reproduce the paper's figures, benchmark.
CARGO ?= cargo
PMP = target/release/pmp

# Built for x86-64-v3 (AVX2, FMA, BMI2: the x86 CPUs of about 2015 on) where the CPU that
# builds has it: plans take about 20 % less time, and every number is the same to the bit
# (Rust never fuses a multiply and an add unasked, so wider vectors change no result;
# the robot's sines are pmp's copy of glibc's sincos, fused where glibc fuses: the same
# numbers as glibc's own on a CPU with FMA, which a portable build calls; checked on
# whole trainings of every method). `make PORTABLE=1 ...` builds for any x86-64,
# e.g. for a cluster whose nodes are older than the machine that builds. Plain `cargo`
# builds portably too, into the same target/ (switching rebuilds).
V3_FLAGS := avx avx2 bmi1 bmi2 f16c fma abm movbe
ifndef PORTABLE
ifeq ($(shell uname -m),x86_64)
ifeq ($(strip $(foreach f,$(V3_FLAGS),$(shell grep -qw $(f) /proc/cpuinfo 2>/dev/null || echo missing))),)
export RUSTFLAGS += -C target-cpu=x86-64-v3
endif
endif
endif

.PHONY: all build run test test-slurm lint figures figures-quick figures-balance figure9 bench count speedup docs-images clean

all: build

build:
	$(CARGO) build --release

# The default experiment: the via-point PMP learned with noise (Figure 4B, Table 1).
run: build
	$(PMP) train --config experiments/fig4b_pmp_noise.toml --out results/train-via-point-pmp

test:
	$(CARGO) test --release

# The SLURM tests on a real cluster of one node (root: installs and starts slurm-wlm and
# munge under /tmp/pmp-slurm-make, runs tests/slurm.rs, stops exactly those daemons).
test-slurm:
	trap 'scripts/slurm-local stop /tmp/pmp-slurm-make' EXIT; \
	eval "$$(scripts/slurm-local start /tmp/pmp-slurm-make)" && \
	PMP_REQUIRE_SLURM=1 $(CARGO) test --release --test slurm

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --release --all-targets -- -D warnings

# Every figure and table of the paper's via-point study (Figures 3-5, Table 1), from the
# configs in experiments/, into results/; results/REPORT.md puts the paper's numbers
# beside ours. About two minutes on 2 cores.
figures: build
	$(PMP) reproduce --task via-point --experiments experiments --out results

# The same pipeline, shortened (a check that it runs, not the figures).
figures-quick: build
	$(PMP) reproduce --quick --out results/quick
	$(PMP) reproduce --task balance --quick --out results/quick

# The balancing robot (section 4.2, PMP and DMP), from the configs experiments/balance_*.toml:
# the baselines that fail, learning with both pushes and the spec's two variants,
# evaluation, generalisation; results/REPORT-balance.md puts the paper's numbers beside
# ours, PMP-M (Figure 12) and the check of its learned model, and beyond the paper the
# composition, re-planning and phase studies. Long: about 6.5 hours on 2 cores on
# 2026-12-22's machine, and 2-3 times faster on 2026-12-24's (measured one training at a
# time, 2026-12-22 / 2026-12-24: the PMP 20 runs x 2000 episodes at each push 25 / 7.5 min,
# DMP-CMA and DMP-PI2 20 x 4000 12-18 / 4-7 min each, the two PMP variants 2-3 / 1 min
# each at 4 x 800 (at 20 x 2000 since: 7.5 and 6 min on 2026-12-24),
# PMP-M 2 x 200 twice 10 / 3 min each, PMP-M with a trust region on torques 10 x 100 10 /
# 5 min and on states (the default) 4 x 1000 35 / 4 min, the phases N = 1..5 10 x 1000
# 10-15 / 3-4 min each; the PMP with 20 roll-outs per evaluation 20 x 2000 at F = 25 and
# -25 about 45 min each, the re-planning study about 30 min on one core and re-planning at
# every step 27 min (both run their settings in parallel over the cores), evaluations,
# generalisation, compositions and the model check a few, all on 2026-12-22's).
# `pmp reproduce --task balance --reuse` keeps trainings (and the re-planning studies)
# already done, and an interrupted training resumes.
figures-balance: build
	$(PMP) reproduce --task balance --experiments experiments --out results

# Figures 9 and 13 alone (results/figure9.png, their rows in results/REPORT-figure9.md):
# the eight trainings they draw, into the folders the whole study uses, keeping those
# already there (--reuse), so `make figures-balance` keeps them too. Their runs share one
# pool of threads, the longest first (as in every study), so no core waits for the last
# run of one training while another has runs to do. From nothing 44.5 min on
# 2026-12-25's fourteenth session's 2 cores (Zen 5; 38.7 min on the fifteenth's with the
# DMPs at the paper's 2000 episodes instead of their 4000), about
# 50 min on 2026-12-24's 2 cores (the PMP 2 x 7.5 min, DMP-CMA and DMP-PI2 4 x 4-7 min at
# their 4000 episodes, the variants 7.5 and 6 min at 20 x 2000), about 2.5 hours on
# 2026-12-22's; seconds when the trainings are there.
# `--figure figure12` and `--figure phases` likewise.
figure9: build
	$(PMP) reproduce --task balance --figure figure9 --reuse --experiments experiments --out results

bench:
	$(CARGO) bench --bench engine

# Speed by instructions rather than time (callgrind; needs valgrind): plan b, and a PMP
# training of 1 run x 20 episodes on one thread without its output. Counts are the same
# from one run and one day to the next, where a shared VM's times vary 2-3x; the README
# ("Speed") and docs/notes/speed.md give the counts of each change.
count: build
	@command -v valgrind >/dev/null || { echo "make count needs valgrind (e.g. apt-get install valgrind)"; exit 1; }
	@d=$$(mktemp -d) && trap 'rm -rf "$$d"' EXIT && \
	count() { what=$$1 fn=$$2; shift 2; \
	  valgrind --tool=callgrind --callgrind-out-file=$$d/cg.out "--toggle-collect=$$fn" "$$@" >$$d/log 2>&1 || { cat $$d/log; exit 1; }; \
	  printf '%-62s %s instructions\n' "$$what" "$$(sed -n 's/.*refs: *//p' $$d/log)"; }; \
	count "plan b (pmp plan --task balance, planner_b_upright.json)" '*plan_constrained*' \
	  $(PMP) plan --task balance --policy experiments/planner_b_upright.json --out $$d/plan && \
	count "PMP training, 1 run x 20 episodes (balance_train.toml)" '*train::run_one*' \
	  $(PMP) train --config experiments/balance_train.toml --runs 1 --episodes 20 --threads 1 --out $$d/train

# Issue 9's time goals as speed-ups over the code the issue measured (commit 794d944),
# both built and timed on this machine in alternating rounds: a figure no day's machine
# changes (scripts/speedup says how; `make speedup ROUNDS=12` for more rounds, `TRAINING=1`
# to time a real training of each build as well).
speedup:
	scripts/speedup $(or $(ROUNDS),6) $(if $(TRAINING),training)

# The README's pictures, regenerated from the code as it is.
docs-images: figures
	mkdir -p docs/img
	$(PMP) plan --policy optimal --out results/plan-optimal
	cp results/fig3_pmp_optimal/trajectories.png docs/img/evaluate_trajectories.png
	cp results/fig3_pmp_optimal/variance.png docs/img/evaluate_variance.png
	cp results/fig4b_pmp_noise/learning_curve.png docs/img/train_learning_curve.png
	cp results/plan-optimal/trajectory.png docs/img/plan_trajectory.png
	cp results/fig5_pmp_target/generalize.png docs/img/generalize_pmp_target.png
	cp results/figure3.png results/figure4a.png results/figure4b.png results/figure5.png docs/img/
	# The balancing robot's pictures, when make figures-balance has run.
	-cp results/evaluate-balance-pmp/joint_angles.png docs/img/balance_joint_angles.png
	-cp results/evaluate-balance-pmp/variance.png docs/img/balance_variance.png
	-cp results/evaluate-balance-pmp/torques.png docs/img/balance_torques.png
	-cp results/evaluate-balance-pmp/snapshots.png docs/img/balance_snapshots.png
	-cp results/evaluate-balance-pmp/movement.gif docs/img/balance_movement.gif
	-cp results/generalize-balance-arm-targets/generalize.png docs/img/balance_arm_targets.png
	-cp results/generalize-balance-arm-starts/generalize.png docs/img/balance_arm_starts.png
	-cp results/figure9.png docs/img/balance_figure9.png
	-cp results/figure12.png docs/img/balance_figure12.png
	-cp results/model-balance/model_accuracy.png docs/img/balance_model_accuracy.png
	-cp results/evaluate-balance-dmp/joint_angles.png docs/img/balance_dmp_joint_angles.png
	-cp results/evaluate-balance-dmp/variance.png docs/img/balance_dmp_variance.png
	-cp results/generalize-balance-dmp-arm-targets/generalize.png docs/img/balance_dmp_arm_targets.png
	-cp results/compose-balance/compose.png docs/img/balance_compose.png
	-cp results/replan-balance/replan.png docs/img/balance_replan.png
	-cp results/figure_phases.png docs/img/balance_phases.png

clean:
	$(CARGO) clean
	rm -rf results/*/
