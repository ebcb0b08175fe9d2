"""The learned models (torch only: nothing here imports an env, a task or the harness).

- :mod:`.encoders`: ResNet image encoder with GroupNorm, xy-coordinate channels and FiLM.
- :mod:`.preprocess`: observation images <-> tensors, and the training augmentation.
- :mod:`.diffusion_policy`: the goal- / language-conditioned diffusion policy that every
  image-based agent (SuSIE's low level, LCBC, Oracle GCBC, MOO) acts with.
- :mod:`.state_encoder`: both cameras -> features, pretrained to regress the simulator's state;
  frozen under :mod:`.feature_policy`, policy heads (LCBC, GCBC, Oracle GCBC) that train on its
  cached features (a CPU recipe that sees every frame many times).
- :mod:`.subgoal`, :mod:`.video`, :mod:`.inverse_dynamics`: SuSIE's subgoal model and UniPi's
  video and inverse dynamics models.
- :mod:`.checkpoint`: ``save_pretrained`` / ``from_pretrained`` directories (safetensors + JSON).
"""
