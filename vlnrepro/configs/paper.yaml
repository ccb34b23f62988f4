name: paper
description: The paper's hyperparameters and resolutions (224 RGB, 256 depth, 50 epochs, batch 16), for a user with real data and a GPU.
seed: 0
notebook_timeout_s: 864000
scenes: {n_train: 61, n_val_unseen: 11, n_test: 18, min_rooms: 4, max_rooms: 8}
env: {navmesh_cell: 0.05, rgb_res: 224, depth_res: 256}
episodes: {r2r_train: 10819, r2r_val_seen: 778, r2r_val_unseen: 1839, r2r_test: 3408, rxr_train: 11000, rxr_val_unseen: 1500}
encoders: {depth_pretrain_views: 50000, depth_pretrain_epochs: 10, batch_size: 64}
predictor: {epochs: 300, batch_size: 64, lr: 1.0e-6, max_train_nodes: 0}
training: {epochs: 50, batch_size: 16, lr_cma: 2.5e-4, lr_vlnbert: 1.0e-5, max_steps: 20}
