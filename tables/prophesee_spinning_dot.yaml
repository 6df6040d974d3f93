# The Prophesee Gen3 spinning-dot recording (../shared/data/prophesee_gen3_spinning_dot_evt2.raw) as a table:
# a 256 x 256 window centred on the dot's circle (centre 314, 202 on the 640 x 480 sensor, radius 107 px),
# halved to the 128 x 128 input. The recording has no flippers: these two are placed where the dot's circle
# (centre 64, 64, radius 53 input px) crosses y = 96, so the policy has something to strike at. Replay at
# --speed 0.077 to bring the dot's 13,000 px/s on the sensor to 500 input px/s (the network's range).
name: prophesee-spinning-dot
sensor: [640, 480]
roi: [186, 75, 256, 256]
input_size: 128
ball_radius: 12
flippers:
  left:  {pivot: [14, 96], length: 24, lowered_deg: 45, raised_deg: 0, radius: 2}
  right: {pivot: [114, 96], length: 24, lowered_deg: 135, raised_deg: 180, radius: 2}
strike: {regime: binary, size: s5}
hold_ms: 100
