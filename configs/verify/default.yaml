# The verification stage: the learned controller checked on the identified model (never the true plant)
# after every iteration, under the training delay; the member keeps its verified iterate of least model
# cost. "converged" needs the critic to stop changing AND its controller to pass (dhp_torch/verify.py).
enabled: true           # false: a critic that stops changing is reported "unverified"
histories: 32           # constant initial histories drawn uniformly in the operating box, besides the plant's φ
min_settled: 1.0        # the share of those rollouts (and φ's) that must settle and stay inside box_scale × the box
box_scale: 5.0          # a rollout must stay within this many times the operating box
u_margin: 1.0           # max |u| may exceed the input box (plant.box.u) by this share
keep: best              # best: the verified iterate of least mean model cost over those rollouts; last: the last verified one
