"""Gymnasium and Stable-Baselines3 integration: an env's latent state as its observation.

Three ways to hand a trained AC-State encoder to an agent:

* :class:`ACStateObservation`, a Gymnasium ``ObservationWrapper``: each observation
  becomes its discrete latent code, ``Discrete(n_codes)`` (a Python ``int``) or a one-hot
  ``Box``. It loads a saved encoder, or trains one on wrap (``pretrain_steps=N``: N
  uniformly random steps in a copy of the env, then :func:`~acstate_wrapper.training.train`).
* :class:`VecACStateObservation` (SB3 ``VecEnvWrapper``) and
  :class:`ACStateVectorObservation` (Gymnasium ``VectorObservationWrapper``, for
  ``gym.make_vec``) encode a whole batch in one forward pass; the SB3 one also encodes
  ``info["terminal_observation"]``.
* :class:`ACStateFeaturesExtractor`, an SB3 features extractor that puts a frozen (or
  fine-tuned) pretrained encoder inside a policy.

The wrappers only read observations: rewards, termination and ``info`` (the
ground-truth ``endo_state``/``exo_state`` included) pass through untouched. Any env with
a ``Box`` observation space works; pretraining also needs a ``Discrete`` action space.

Each wrapper takes ``device=`` (default ``"cpu"``) and returns numpy codes from any
device; the extractor follows its policy's device.

Modules: :mod:`.gym_wrappers` (Gymnasium), :mod:`.sb3` (Stable-Baselines3, the only
module that imports it), :mod:`.pretraining` (train on wrap), :mod:`.encoder_source`
(loading and space checks they share) and :mod:`.tensorboard` (a record callback that
logs training and exploration curves; the only module that imports TensorBoard).
"""
