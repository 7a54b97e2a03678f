"""The brax agents the RL baselines train, one module each (brax keeps one agent per folder).

Each module gives the same names, which is all the rest of baselines/ knows of an agent:

- NAME, DEFAULTS (brax trainer arguments), NETWORK_ARGUMENTS (factory arguments a run may set);
- trainer(): brax's train module; network_factory(network): brax's network factory, bound;
- inference_fn(nets): brax's make_policy(params, deterministic);
- init_params(nets, key), trained_params(init): every parameter set, and the tuple `train` returns;
- training_plan(hyper): how many env steps brax trains for these arguments;
- make_loop(method, env, hyper, seed): the run's training loop over one state pytree (ppo_loop.py,
  sac_loop.py), with the method's options; baselines/resumable.py drives it epoch by epoch;
- learner_update_flops(nets, params, hyper, observation_size, action_size): FLOPs per update, updates.

baselines/methods.py pairs them with the method options (HER, OU noise) in the registry.
"""
