"""The paper's characterisation numbers, carried as reference data.

Source: "Can Spiking Neural Networks play pinball?" (seed/000_e9d2b59595506888.txt);
each constant names the table or figure it comes from.
"""

RF_SIZES = (3, 5, 7, 9, 11)
DT_MS = (16.7, 40.0, 100.0)
SIGMAS = (10.0, 30.0, 50.0, 150.0)

#: Table "Direction detection accuracy (average over all directions) for different
#: receptive field sizes ... and ΔT values" (tab:ref-size-delta-t), percent.
DIRECTION_ACCURACY = {
    16.7: {3: 68.50, 5: 82.73, 7: 73.64, 9: 51.89, 11: 31.77},
    40.0: {3: 74.78, 5: 85.82, 7: 77.47, 9: 58.13, 11: 36.74},
    100.0: {3: 80.46, 5: 88.58, 7: 81.06, 9: 65.87, 11: 44.47},
}
DIRECTION_ACCURACY_SOURCE = "Table tab:ref-size-delta-t (direction detection accuracy)"

#: Table "Normalised speed estimation performance derived from the MFR of the
#: winning DS population" (tab:mfr_speed_results): metric -> rf -> [16.7, 40, 100].
SPEED = {
    "r": {3: [0.873, 0.906, 0.936], 5: [0.871, 0.902, 0.931], 7: [0.788, 0.827, 0.895],
          9: [0.715, 0.779, 0.852], 11: [0.540, 0.603, 0.725]},
    "r2": {3: [0.761, 0.821, 0.876], 5: [0.758, 0.813, 0.866], 7: [0.621, 0.683, 0.802],
           9: [0.511, 0.606, 0.726], 11: [0.291, 0.364, 0.525]},
    "mae": {3: [0.374, 0.338, 0.291], 5: [0.396, 0.348, 0.283], 7: [0.471, 0.422, 0.349],
            9: [0.575, 0.516, 0.419], 11: [0.702, 0.659, 0.571]},
    "rmse": {3: [0.488, 0.423, 0.353], 5: [0.491, 0.432, 0.366], 7: [0.616, 0.563, 0.445],
             9: [0.699, 0.628, 0.523], 11: [0.842, 0.798, 0.689]},
}
SPEED_SOURCE = "Table tab:mfr_speed_results (normalised speed estimation)"


def paper_speed(metric: str, rf: int, dt: float):
    row = SPEED.get(metric, {}).get(int(rf))
    if row is None:
        return None
    for k, d in enumerate(DT_MS):
        if abs(d - float(dt)) < 1e-6:
            return row[k]
    return None


#: Table "Number of neurons in each population" (tab:neuron_count), RF 3x3.
NEURON_COUNT = {"input": 16384, "filter_map": 4096, "segment_map": 484, "ds (8 populations)": 3612,
                "ds_wta": 8, "angle_readout": 36, "total": 24620}
NEURON_COUNT_SOURCE = "Table tab:neuron_count"

#: Table "Synaptic delays between successive layers" (tab:synaptic_delays), ms.
DELAYS = {"input->filter_map": 1, "filter_map->segment_map": 1, "segment_map->ds": 2,
          "ds->ds_wta / ds->angle_readout": 1}
DELAYS_DETAIL = {"segment_map->ds:trigger": 1, "segment_map->ds:facilitation": 2}
DELAYS_SOURCE = "Table tab:synaptic_delays; Section System efficiency (latency)"
NETWORK_LATENCY_MS = 5.0
REACTION_TIME_MS = 21.7
ACCUMULATION_MS = 16.7

#: Table "Approximate spike activity and corresponding dynamic energy consumption
#: per population" (tab:energy_population_breakdown): spikes per ΔT = 16.7 ms window,
#: energy in nJ at 8 nJ per synaptic event (the paper counts one event per spike).
ENERGY_SPIKES = {"filter_map": 101, "segment_map": 8, "ds_270": 2, "ds_90": 32, "ds_0": 15, "ds_180": 11,
                 "ds_315": 1, "ds_135": 16, "ds_45": 16, "ds_225": 1, "ds_wta": 15, "angle_readout": 91}
ENERGY_TOTAL_SPIKES = 309
ENERGY_TOTAL_NJ = 2472
DYNAMIC_POWER_UW = 148.0
NJ_PER_EVENT = 8.0
ENERGY_SOURCE = "Table tab:energy_population_breakdown; Section System efficiency (dynamic power)"
#: the paper's names of the 8 DS populations (Table tab:energy_population_breakdown), by preferred direction
DIRECTION_NAMES = {0: "Rightward", 45: "Diagonal BL-TR", 90: "Upward", 135: "Diagonal BR-TL", 180: "Leftward",
                   225: "Diagonal TR-BL", 270: "Downward", 315: "Diagonal TL-BR"}

#: Section "Angle specificity" / Figure fig:circular: qualitative only (no numbers).
ANGLE_SOURCE = ("Figure fig:circular (AR activity on circular trajectories at 1000 px/s, sigma 10/30/50/150, "
                "RF 3x3 and 5x5): qualitative — RF 3x3 specific, sigma 10 confined to the 8 DS directions, "
                "sigma 150 broad; RF 5x5 broad for every sigma; sigma = 30 selected")
