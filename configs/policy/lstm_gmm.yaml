# LSTM-GMM (robomimic BC-RNN-GMM, paper eq. 3). CPU profile: small CNN per camera, 400-unit LSTM
# (robomimic's image configs use 1000). Train with batch_size=16 (windows of seq_length steps).
name: lstm_gmm
encoder: small_cnn
crop: 76
num_keypoints: 32
feature_dim: 64
rnn_hidden: 400
rnn_layers: 2
seq_length: 10
num_modes: 5
min_std: 1.0e-4
eval_std: 1.0e-4
eval_sample_mode: true
