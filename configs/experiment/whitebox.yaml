# Table I: per algorithm and training seed, clean / uniform noise / its own UAP (selected on validation seeds).
name: whitebox
eps255: 16                 # ε = 16/255 in [0, 1] pixel space, the same for every algorithm
episodes: 50               # test seeds per cell (paper: 50 × 3 training seeds)
random: true               # uniform-noise baseline at the same ε
