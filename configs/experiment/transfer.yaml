# Table II: rows = attacker (random + each algorithm), columns = target algorithm, same ε for all.
# Diagonal = grey-box: the UAP of seed i on seeds j != i of the same algorithm (6 pairs for 3 seeds);
# off-diagonal = black-box: the UAP of every source seed on every target seed (9 pairs).
name: transfer
eps255: 16
episodes: ${oc.select:profile.episodes.transfer,10}   # per (source seed, target seed) pair; the paper: 10 rollouts
                           #   per pair (profile=cpu_v2: 20)
attackers: null            # default: [random, *algorithms]
source_seeds: null         # default: all train_seeds (the UAPs are the white-box ones: crafted once)
