# snn-pinball table: input px (see closed_loop/table_file.py)
name: pinballsim
sensor: [128, 128]
roi: [0, 0, 128, 128]
input_size: 128
ball_radius: 7.5
flippers:
  left:
    pivot: [32.0, 82.0]
    length: 22.625
    lowered_deg: 45.0
    raised_deg: 0.0
    radius: 2.0
  right:
    pivot: [96.0, 82.0]
    length: 22.625
    lowered_deg: 135.0
    raised_deg: 180.0
    radius: 2.0
strike: {regime: binary, size: s5}
hold_ms: 100.0
