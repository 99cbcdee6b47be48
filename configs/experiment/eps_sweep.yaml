# Fig. 2: success vs ε, each point the policy's own UAP crafted at that ε (ε = 0: the clean cell).
name: eps_sweep
eps255: [0, 1, 2, 4, 8, 16, 32]
episodes: 20               # fewer than Table I on the CPU profile (every ε is a new UAP); paper: 50
train_seeds: null          # default: all train_seeds; e.g. [0] to sweep one seed per algorithm
