#!/usr/bin/env bash
# Regenerate the README's figures from the demo: `make figures`.
set -euo pipefail
cd "$(dirname "$0")/.."
out=results/demo
.venv/bin/coopctrl demo --out "$out" --quiet
cp "$out/paper-1d/fig6_estimation_error.png" docs/figures/paper1d_fig6_estimation_error.png
cp "$out/paper-1d/fig7_tracking_error.png" docs/figures/paper1d_fig7_tracking_error.png
cp "$out/paper-1d/fig8_control_inputs.png" docs/figures/paper1d_fig8_control_inputs.png
cp "$out/youbots-3d/estimation_errors.png" docs/figures/youbots3d_estimation_errors.png
cp "$out/youbots-3d/tracking_errors.png" docs/figures/youbots3d_tracking_errors.png
cp "$out/youbots-3d/estimators.png" docs/figures/youbots3d_estimators.png
.venv/bin/python examples/spike_recovery.py docs/figures/spike_recovery.png >/dev/null
.venv/bin/python examples/delay_study.py docs/figures/delay_study.png >/dev/null
# the shipped recording (the deviated run at 25 Hz) and the README's picture of it
.venv/bin/coopctrl youbots-3d --out results/recording --record --record-every 4 --quiet
cp results/recording/deviated.mcap docs/recordings/youbots3d_deviated.mcap
cp results/recording/foxglove_layout.json docs/recordings/foxglove_layout.json
.venv/bin/python docs/plot_recording.py docs/recordings/youbots3d_deviated.mcap docs/figures/recording.png
.venv/bin/coopctrl crosscheck --out results/crosscheck --quiet
cp results/crosscheck/crosscheck.png docs/figures/mujoco_crosscheck.png
.venv/bin/coopctrl compliance --out results/compliance --quiet
cp results/compliance/compliance.png docs/figures/mujoco_compliance.png
.venv/bin/coopctrl grasp-friction --out results/grasp-friction --quiet
cp results/grasp-friction/grasp_friction.png docs/figures/grasp_friction.png
if command -v chromium >/dev/null 2>&1; then
    profile=$(mktemp -d)
    chromium --headless --no-sandbox --disable-gpu --use-gl=swiftshader --enable-unsafe-swiftshader \
        --disable-background-networking --disable-component-update --disable-sync --no-first-run \
        --user-data-dir="$profile" --window-size=1000,600 --virtual-time-budget=9000 \
        --screenshot=docs/figures/youbots3d_animation.png "file://$PWD/$out/youbots-3d/animation.html" \
        >/dev/null 2>&1
    rm -rf "$profile"
fi
echo "figures in docs/figures/"
