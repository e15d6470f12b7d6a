"""Real motion capture into the fleet: ``scaffold mocap`` (docs/deploy.md, "Motion capture").

- ``naming``    rigid-body names -> robot and human ids (``--map``)
- ``geometry``  the mocap frame -> the fleet's world frame
- ``velocity``  least-squares velocity over a short window
- ``clock``     when a frame's arrival time may stand for its capture time
- ``tracker``   frames in, Poses out (pure bookkeeping)
- ``status``    the bridge's status message and key
- ``systems``   the supported systems and their options
- ``bridge``    reader threads, supervision, reconnection, publication
- ``bridge_cmd`` the command line; ``bench`` an end-to-end measurement
"""
