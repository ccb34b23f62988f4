name: smoke
description: A handful of tiny houses, tens of episodes, 1 epoch, 32-64 px. Every notebook end to end in minutes (CI).
seed: 0
notebook_timeout_s: 1500  # the agent tables train ~10 tiny runs each
scenes: {n_train: 3, n_val_unseen: 1, n_test: 1, min_rooms: 3, max_rooms: 4}
env: {navmesh_cell: 0.05, rgb_res: 32, depth_res: 32}
episodes: {r2r_train: 24, r2r_val_seen: 8, r2r_val_unseen: 8, r2r_test: 8, rxr_train: 8, rxr_val_unseen: 4}
encoders: {depth_pretrain_views: 384, depth_pretrain_epochs: 4, batch_size: 32}
predictor: {epochs: 2, batch_size: 16, lr: 1.0e-3, max_train_nodes: 64, train_houses: 5, seeds: 2, rotation_augment: true, workers: 2}
training: {epochs: 1, batch_size: 4, max_steps: 10, max_episodes_train: 16, max_episodes_eval: 8, observations: lattice, lattice_spacing: 1.0,
           network: {modality_dim: 32, word_embedding_dim: 32, hidden_dim: 64, bert_cross_layers: 1, language_no_grad: true}}
