"""The client floor: one adapter module per API over the simulator floor.

PettingZoo (:mod:`~masenv.clients.pettingzoo_env`), Gymnasium
(:mod:`~masenv.clients.gymnasium_env`), Stable-Baselines3
(:mod:`~masenv.clients.sb3_vec_env`), TorchRL (:mod:`~masenv.clients.torchrl_env`),
RLlib (:mod:`~masenv.clients.rllib_env`), the learner view, episode infos, rendering
and registration. Each module is the only place that knows its API.
"""
