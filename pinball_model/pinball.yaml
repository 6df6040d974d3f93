# The spiking-based pinball (sP) network of "Can Spiking Neural Networks play
# pinball?": event camera -> Gaussian filter map -> receptive-field
# segmentation -> 8 direction-selective TDE populations -> DS WTA and a
# 36-neuron angle readout. 24,620 neurons (16,384 / 4,096 / 484 / 3,612 / 8 / 36).
#
# Units are PyNN's: ms, nF, mV, nA. Weights are magnitudes (nA); the receptor
# gives the sign. Delays are whole 1 ms steps (paper, synaptic-delay table).
# pinball_model/builder.py builds this same graph (a test holds them equal)
# and the variants the paper sweeps (RF size 3..11, angular sigma 10..150).
#
# Neuron parameters: sPyNNaker's published sEMD example (cm 0.25, tau_m 10,
# tau_refrac 1, v_rest -60, v_reset -85, v_thresh -50, scaling_factor 100).
# The paper gives kernels and w_ij but no absolute weights; those below make
# every one of 8 directions x 200/500/1000 px/s win in its own DS population
# (tests/test_pinball_acceptance.py; counts in the issue note).
#
# The DS WTA's weights (0.02 per TDE, lateral inhibition 5.0) and its units'
# parameters come from a grid search on recorded DS spikes (`snn-pinball tune
# --stage wta`, experiments/tune.py, docs/tuning.md): 92 % direction accuracy
# at RF 3x3 / dT 16.7 ms (was 80 % with 0.05 / 0.5 and the readout's LIF).
#
# TDE timing with these weights (trigger tau 20 ms, one trigger spike of
# weight 0.2 -> peak current 0.2 * init = 0.195 nA):
#   - reuse: while I_trig >= 0.001 (33 * 2^-15) the TDE keeps the multiplier it
#     latched, whatever the new direction: tau*ln(0.195/0.001007) = 105 ms;
#   - deaf: then until the flush zeroes trig_old: tau*ln(33) = 70 ms;
#   - then it re-arms. (With trigger tau 5 ms: 26 ms and 17 ms.)
format: snn-graph/1
name: pinball
dt: 1.0
metadata:
  paper: Can Spiking Neural Networks play pinball?
  rf_size: 3
  sigma_deg: 30.0
  directions_deg: [0, 45, 90, 135, 180, 225, 270, 315]

populations:
  # 128x128 region of interest; positive (leading-edge) events only, as the paper.
  input:
    shape: [128, 128]
    model: SpikeSource
    params: {polarity: positive}

  # 3x3 Gaussian (sigma 0.8, sum 1), stride 2, pad 1: cell o centred on pixel 2o.
  filter_map:
    shape: [64, 64]
    model: LIF
    params: &filter
      tau_m: 10.0
      cm: 0.25
      v_rest: -60.0
      v_reset: -85.0
      v_thresh: -50.0
      tau_refrac: 1.0
      tau_syn_E: 5.0
      tau_syn_I: 20.0

  # 3x3 receptive fields over the filter map padded 64 -> 66 (one cell each side).
  # tau_syn_E 20 so a cell fires a short burst per passage (with 5 it fires
  # once and direction selectivity collapses).
  segment_map:
    shape: [22, 22]
    model: LIF
    params:
      <<: *filter
      tau_syn_E: 20.0

  # Direction-selective TDE populations over pairs of neighbouring segment
  # cells; 0 deg = right, 90 deg = up. Horizontal/vertical pairs: 22x21 = 462
  # cells, diagonal pairs: 21x21 = 441 cells; 3,612 in all.
  ds_0:   {shape: [22, 21], model: TDE, params: &tde {tau_m: 10.0, cm: 0.25, v_rest: -60.0, v_reset: -85.0, v_thresh: -50.0, tau_refrac: 1.0, tau_syn_E: 20.0, tau_syn_E2: 20.0, tau_syn_I: 20.0, scaling_factor: 100.0}}
  ds_45:  {shape: [21, 21], model: TDE, params: *tde}
  ds_90:  {shape: [21, 22], model: TDE, params: *tde}
  ds_135: {shape: [21, 21], model: TDE, params: *tde}
  ds_180: {shape: [22, 21], model: TDE, params: *tde}
  ds_225: {shape: [21, 21], model: TDE, params: *tde}
  ds_270: {shape: [21, 22], model: TDE, params: *tde}
  ds_315: {shape: [21, 21], model: TDE, params: *tde}

  # One unit per DS population (index k <-> direction 45k), lateral inhibition.
  # A near-perfect integrator (tau_m 1 s) with fast, strong inhibition
  # (tau_syn_I 1, weight 5): its spikes count its population's spikes, so the
  # largest DS population wins (with tau_m 10 and weak inhibition the first
  # unit to reach threshold won, and 10 points of accuracy were lost). Chosen
  # by `snn-pinball tune --stage wta` under the 21.7 ms onset limit.
  ds_wta:
    shape: [8]
    model: LIF
    params:
      tau_m: 1000.0
      cm: 0.25
      v_rest: -60.0
      v_reset: -60.0
      v_thresh: -50.0
      tau_refrac: 1.0
      tau_syn_E: 20.0
      tau_syn_I: 1.0

  # 36 neurons, neuron j prefers 10j deg.
  angle_readout:
    shape: [36]
    model: LIF
    params:
      tau_m: 10.0
      cm: 0.25
      v_rest: -60.0
      v_reset: -60.0
      v_thresh: -50.0
      tau_refrac: 1.0
      tau_syn_E: 20.0
      tau_syn_I: 20.0

projections:
  - name: input->filter_map
    pre: input
    post: filter_map
    receptor: excitatory
    connector: {type: Conv2d, kernel: {gaussian: {size: 3, sigma: 0.8}}, stride: 2, padding: 1}
    weight: 1.5          # x normalised kernel (a sum-1 kernel alone cannot drive cm 0.25 nF)
    delay: 1.0

  - name: filter_map->segment_map
    pre: filter_map
    post: segment_map
    receptor: excitatory
    connector: {type: SumPool2d, size: 3, padding: 1}
    weight: 0.45         # per filter-map cell of a receptive field
    delay: 1.0

  # Each DS population: the cell the motion reaches first feeds facilitation
  # (delay 2 ms), the second feeds the trigger (delay 1 ms). dx, dy are the
  # offsets of that cell within the pair.
  - {name: "segment_map->ds_0:facilitation",   pre: segment_map, post: ds_0,   receptor: facilitation, connector: {type: Neighbour, dx: 0, dy: 0}, weight: 0.2, delay: 2.0}
  - {name: "segment_map->ds_0:trigger",        pre: segment_map, post: ds_0,   receptor: trigger,      connector: {type: Neighbour, dx: 1, dy: 0}, weight: 0.2, delay: 1.0}
  - {name: "segment_map->ds_45:facilitation",  pre: segment_map, post: ds_45,  receptor: facilitation, connector: {type: Neighbour, dx: 0, dy: 1}, weight: 0.2, delay: 2.0}
  - {name: "segment_map->ds_45:trigger",       pre: segment_map, post: ds_45,  receptor: trigger,      connector: {type: Neighbour, dx: 1, dy: 0}, weight: 0.2, delay: 1.0}
  - {name: "segment_map->ds_90:facilitation",  pre: segment_map, post: ds_90,  receptor: facilitation, connector: {type: Neighbour, dx: 0, dy: 1}, weight: 0.2, delay: 2.0}
  - {name: "segment_map->ds_90:trigger",       pre: segment_map, post: ds_90,  receptor: trigger,      connector: {type: Neighbour, dx: 0, dy: 0}, weight: 0.2, delay: 1.0}
  - {name: "segment_map->ds_135:facilitation", pre: segment_map, post: ds_135, receptor: facilitation, connector: {type: Neighbour, dx: 1, dy: 1}, weight: 0.2, delay: 2.0}
  - {name: "segment_map->ds_135:trigger",      pre: segment_map, post: ds_135, receptor: trigger,      connector: {type: Neighbour, dx: 0, dy: 0}, weight: 0.2, delay: 1.0}
  - {name: "segment_map->ds_180:facilitation", pre: segment_map, post: ds_180, receptor: facilitation, connector: {type: Neighbour, dx: 1, dy: 0}, weight: 0.2, delay: 2.0}
  - {name: "segment_map->ds_180:trigger",      pre: segment_map, post: ds_180, receptor: trigger,      connector: {type: Neighbour, dx: 0, dy: 0}, weight: 0.2, delay: 1.0}
  - {name: "segment_map->ds_225:facilitation", pre: segment_map, post: ds_225, receptor: facilitation, connector: {type: Neighbour, dx: 1, dy: 0}, weight: 0.2, delay: 2.0}
  - {name: "segment_map->ds_225:trigger",      pre: segment_map, post: ds_225, receptor: trigger,      connector: {type: Neighbour, dx: 0, dy: 1}, weight: 0.2, delay: 1.0}
  - {name: "segment_map->ds_270:facilitation", pre: segment_map, post: ds_270, receptor: facilitation, connector: {type: Neighbour, dx: 0, dy: 0}, weight: 0.2, delay: 2.0}
  - {name: "segment_map->ds_270:trigger",      pre: segment_map, post: ds_270, receptor: trigger,      connector: {type: Neighbour, dx: 0, dy: 1}, weight: 0.2, delay: 1.0}
  - {name: "segment_map->ds_315:facilitation", pre: segment_map, post: ds_315, receptor: facilitation, connector: {type: Neighbour, dx: 0, dy: 0}, weight: 0.2, delay: 2.0}
  - {name: "segment_map->ds_315:trigger",      pre: segment_map, post: ds_315, receptor: trigger,      connector: {type: Neighbour, dx: 1, dy: 1}, weight: 0.2, delay: 1.0}

  # DS -> WTA: each TDE to its direction's unit, 0.02 per connection.
  # DS -> angle readout: 25 * w_ij / N_i per connection (w_ij of the paper,
  # sigma 30 deg, split evenly over the N_i cells of DS population i; a gain
  # of 50 saturates the readout at 1000 px/s and flattens its peak).
  - {name: ds_0->ds_wta,          pre: ds_0,   post: ds_wta,        receptor: excitatory, connector: {type: PopulationToOne, target: 0}, weight: 0.02, delay: 1.0}
  - {name: ds_0->angle_readout,   pre: ds_0,   post: angle_readout, receptor: excitatory, connector: {type: GaussianAngular, sigma_deg: 30.0, pre_angle_deg: 0.0, n_directions: 8}, weight: 25.0, delay: 1.0}
  - {name: ds_45->ds_wta,         pre: ds_45,  post: ds_wta,        receptor: excitatory, connector: {type: PopulationToOne, target: 1}, weight: 0.02, delay: 1.0}
  - {name: ds_45->angle_readout,  pre: ds_45,  post: angle_readout, receptor: excitatory, connector: {type: GaussianAngular, sigma_deg: 30.0, pre_angle_deg: 45.0, n_directions: 8}, weight: 25.0, delay: 1.0}
  - {name: ds_90->ds_wta,         pre: ds_90,  post: ds_wta,        receptor: excitatory, connector: {type: PopulationToOne, target: 2}, weight: 0.02, delay: 1.0}
  - {name: ds_90->angle_readout,  pre: ds_90,  post: angle_readout, receptor: excitatory, connector: {type: GaussianAngular, sigma_deg: 30.0, pre_angle_deg: 90.0, n_directions: 8}, weight: 25.0, delay: 1.0}
  - {name: ds_135->ds_wta,        pre: ds_135, post: ds_wta,        receptor: excitatory, connector: {type: PopulationToOne, target: 3}, weight: 0.02, delay: 1.0}
  - {name: ds_135->angle_readout, pre: ds_135, post: angle_readout, receptor: excitatory, connector: {type: GaussianAngular, sigma_deg: 30.0, pre_angle_deg: 135.0, n_directions: 8}, weight: 25.0, delay: 1.0}
  - {name: ds_180->ds_wta,        pre: ds_180, post: ds_wta,        receptor: excitatory, connector: {type: PopulationToOne, target: 4}, weight: 0.02, delay: 1.0}
  - {name: ds_180->angle_readout, pre: ds_180, post: angle_readout, receptor: excitatory, connector: {type: GaussianAngular, sigma_deg: 30.0, pre_angle_deg: 180.0, n_directions: 8}, weight: 25.0, delay: 1.0}
  - {name: ds_225->ds_wta,        pre: ds_225, post: ds_wta,        receptor: excitatory, connector: {type: PopulationToOne, target: 5}, weight: 0.02, delay: 1.0}
  - {name: ds_225->angle_readout, pre: ds_225, post: angle_readout, receptor: excitatory, connector: {type: GaussianAngular, sigma_deg: 30.0, pre_angle_deg: 225.0, n_directions: 8}, weight: 25.0, delay: 1.0}
  - {name: ds_270->ds_wta,        pre: ds_270, post: ds_wta,        receptor: excitatory, connector: {type: PopulationToOne, target: 6}, weight: 0.02, delay: 1.0}
  - {name: ds_270->angle_readout, pre: ds_270, post: angle_readout, receptor: excitatory, connector: {type: GaussianAngular, sigma_deg: 30.0, pre_angle_deg: 270.0, n_directions: 8}, weight: 25.0, delay: 1.0}
  - {name: ds_315->ds_wta,        pre: ds_315, post: ds_wta,        receptor: excitatory, connector: {type: PopulationToOne, target: 7}, weight: 0.02, delay: 1.0}
  - {name: ds_315->angle_readout, pre: ds_315, post: angle_readout, receptor: excitatory, connector: {type: GaussianAngular, sigma_deg: 30.0, pre_angle_deg: 315.0, n_directions: 8}, weight: 25.0, delay: 1.0}

  # Winner-take-all within each readout (recurrent, so declared).
  - {name: "ds_wta:lateral_inhibition",        pre: ds_wta,        post: ds_wta,        receptor: inhibitory, connector: {type: LateralInhibition}, weight: 5.0, delay: 1.0, recurrent: true}
  - {name: "angle_readout:lateral_inhibition", pre: angle_readout, post: angle_readout, receptor: inhibitory, connector: {type: LateralInhibition}, weight: 0.3, delay: 1.0, recurrent: true}
