# The pedestrian-vehicle game (Supp. Note 1). These are the paper's values; every field is
# optional and defaults to the paper. Load with harness.game.load_game_config("scenarios/game.yaml").
game:
  dt: 0.05            # s, 20 Hz (Supp. Note 1.2)
  ped:                # Tables S1, S2, S4
    v_min: 0.0
    v_max: 3.0
    v0: 1.5
    a_acc: 1.5
    a_dec: 3.0
    start: -15.0
    destination: 2.5
    hitbox_w: 1.0
    hitbox_h: 2.0
    collision_penalty: -150.0
    svo_alpha: 2.0
  veh:
    v_min: 0.0
    v_max: 6.0
    v0: 3.0
    a_acc: 3.0
    a_dec: 6.0
    start: -30.0
    destination: 5.0
    hitbox_w: 2.0
    hitbox_h: 4.0
    collision_penalty: -100.0
    svo_alpha: 1.0
  r_ini: 50.0         # Table S4
  r_first: 50.0
  k: 16.666666666666668   # 50/3 points per second of acc/dec
  c_max: 50.0
  max_duration_s: 60.0    # safety cap (not in the paper), see docs/decisions.md
  svo_v_mean: 3.0
