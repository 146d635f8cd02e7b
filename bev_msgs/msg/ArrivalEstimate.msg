# Arrival estimate along the active route plan (arrival_node, topic arrival_estimate, 1 Hz in the
# time of the inputs): distance and energy to go, the SOC on arrival with bounds, the probability
# of arriving above the minimum SOC and the margin.  core/arrival.py explains the model.
#
# Energies + = discharge, battery terminal energy.  SOC on the basis of the vehicle preset's
# capacity (the EKF's, and the BMS's SoC of the TUM car).  Bounds at `confidence` (two-sided, normal); their variance carries the
# SOC estimate's variance, the calibration's std (or the preset prior's), the plan-to-profile
# uncertainty (the price of not knowing the driver, measured on real trips) and the model's
# residual error.  No field is ever NaN: numbers that do not apply are 0 (see status).

std_msgs/Header header            # stamp of the latest input (soc_estimate / drive_sample) used

uint8 STATUS_OK = 0               # an estimate along a valid plan
uint8 STATUS_NO_PLAN = 1          # no plan received yet (numbers 0)
uint8 STATUS_WAITING = 2          # plan held, waiting for the first soc_estimate (numbers 0)
uint8 STATUS_ARRIVED = 3          # at or past the end of the plan (distance to go 0)
uint8 STATUS_PLAN_REJECTED = 4    # the last plan could not be driven (message says why; numbers 0)
uint8 STATUS_PLAN_BEHIND = 5      # the plan ends behind the car: shorter than the distance driven
#                                   since its origin (numbers 0)
uint8 STATUS_UNREACHABLE = 6      # the plan is far longer than a full pack could ever drive: not
#                                   simulated; energy_to_go is the lowest it could take, probability 0
uint8 status
string message                    # why, for every status but OK ("" for OK)
string plan_id                    # the plan's id

bool calibrated                   # true: the model calibration received on model_calibration is
#                                   used; false: the preset prior (no calibration published)

float64 progress_m                # distance driven along the plan [m]
float64 plan_length_m             # [m]
float64 distance_to_go_m          # [m], >= 0
float64 time_to_go_s              # expected driving time to the end (the profile's) [s]

float64 energy_to_go_wh           # battery energy from here to the end [Wh]
float64 energy_to_go_lower_wh     # [Wh]
float64 energy_to_go_upper_wh     # [Wh]
float64 energy_std_wh             # 1 sigma [Wh]

float64 soc_now                   # SOC the estimate starts from [1] (see soc_basis)
string soc_basis                  # what soc_now is: "bms" = the BMS's reported SoC (arrival_node
#                                   bms_soc_topic; the last reading, carried by the change of
#                                   soc_estimate since it), "ekf" = soc_estimate
float64 ekf_soc_now               # the EKF's SOC estimate (soc_estimate) [1]; 0 before the first
float64 soc_at_arrival            # predicted SOC at the end of the plan [1]; < 0: what the route
#                                   needs below empty
float64 soc_at_arrival_lower      # [1]
float64 soc_at_arrival_upper      # [1]
float64 soc_at_arrival_std        # 1 sigma [1]
float64 min_soc                   # the minimum SOC the probability and margin refer to [1]
float64 probability_arrival       # P(SOC on arrival >= min_soc) [0..1]
float64 margin_m                  # + : distance beyond the end the SOC above min_soc would still
#                                   drive at the plan's consumption ahead; - : distance short of
#                                   the end (where the SOC along the plan meets min_soc) [m]
float64 confidence                # probability the bounds are meant to cover [1], e.g. 0.9

float64 aux_ahead_mean_w          # mean aux draw assumed ahead [W]
float64 std_soc_now_wh            # parts of the uncertainty, 1 sigma in Wh of energy: the SOC now,
float64 std_calibration_wh        #   the calibration,
float64 std_plan_wh               #   the plan-to-profile price,
float64 std_other_wh              #   the rest (model residual, HVAC belief, random walks, height)
