name: full
description: The embedded benchmark at the paper's data scale for 2 CPU cores. Non-agent notebooks fit 60 min each (03 in 51 min cold, REPRODUCE.md); agents train 18 epochs (at 6 they did not yet use the instruction), so the agent grid takes ~27 h and is regenerated in parts (notebook `rows`).
seed: 0
notebook_timeout_s: 7200  # the budget is 60 min per notebook; 03 takes ~51 min cold (REPRODUCE.md), the margin is for slower machines
scenes: {n_train: 24, n_val_unseen: 11, n_test: 6, min_rooms: 4, max_rooms: 7}
env: {navmesh_cell: 0.05, rgb_res: 64, depth_res: 64}
episodes: {r2r_train: 600, r2r_val_seen: 300, r2r_val_unseen: 600, r2r_test: 300, rxr_train: 600, rxr_val_unseen: 300}
encoders: {depth_pretrain_views: 6000, depth_pretrain_epochs: 4, batch_size: 64}
predictor: {epochs: 4, batch_size: 64, lr: 3.0e-4, max_train_nodes: 0, train_houses: 360, seeds: 3, rotation_augment: true, workers: 2}
training: {epochs: 18, batch_size: 8, lr_vlnbert: 1.0e-4, max_steps: 20, max_episodes_train: 0, max_episodes_eval: 100, observations: lattice, lattice_spacing: 0.5}
