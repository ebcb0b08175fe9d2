"""The SuSIE paper's real-world scenes on a simulated WidowX 250s (BridgeData V2's robot).

``robot`` (the arm, from the Interbotix wx250s kinematics), ``controller`` (Cartesian IK),
``objects`` and ``furniture`` (the parts), ``scenes`` (scenes A, B and C, their camera),
``placement`` (where objects start), ``env`` (:class:`~susie_bench.envs.widowx.env.WidowXEnv`),
``training_scenes`` (the bridge-like training scenes), ``hand`` (the video-only clips of a hand).
"""
