# Online calibration of the energy model from the measured pack power (core/calibration.py,
# LoadCalibrator): the drive's corrections of the preset's road load and of the aux draw the
# log does not show, each with its 1-sigma std, how well the data determined it (excitation:
# 0 = the prior only, 1 = fully determined by the data) and what it was learned over.
#
# Factors multiply the preset's rolling force (c_rr M g cos(grade), or the EPA A term), its
# C_d A (or the EPA B and C terms) and its mass (inertia and grade forces): 1 = the preset.
# The aux offset adds to the aux power the model is given (+ = more draw).  The calibrated
# model is the same backward chain with VehicleParams corrected this way
# (core.calibration.Calibration.vehicle) and the aux offset added.  A correction the estimator
# was configured without is reported at its reference value (factor 1, 0 W) with std 0 and
# excitation 0.  Fields = core.calibration.Calibration.msg_fields() (a test keeps them equal).

std_msgs/Header header                # stamp of the last sample of the last window used

float64 rolling_factor                # rolling force / preset's [1]
float64 rolling_factor_std            # [1]
float64 rolling_excitation            # [0..1]
float64 aero_factor                   # C_d A / preset's [1]
float64 aero_factor_std               # [1]
float64 aero_excitation               # [0..1]
float64 mass_factor                   # mass / preset's [1]
float64 mass_factor_std               # [1]
float64 mass_excitation               # [0..1]

float64 aux_offset_w                  # unlogged aux draw now [W] (steady part + start-up part)
float64 aux_steady_w                  # the steady part of aux_offset_w [W] (no start-up part)
float64 aux_offset_std_w              # [W] (steady part)
float64 aux_excitation                # [0..1] (steady part)

float64 rolling_cold_excess           # cold-start excess of the rolling factor now [1]; decays
#                                       with the distance driven (cold drivetrain and tyres)
float64 height_error_m                # GPS height error now [m] (true - logged); the grade ahead
#                                       gives it back as the error returns to 0
float64 height_error_std_m            # [m]

float64 distance_learned_m            # distance of the windows used since the start [m]
float64 time_learned_s                # time of the windows used since the start [s]
uint32 updates                        # windows used
uint32 rejected_windows               # windows down-weighted as outliers (gate)
uint32 changes_detected               # sudden changes detected: a level state jumped (heater
#                                       on, a trailer, ...) or a hill the GPS height does not
#                                       show (core/calibration, change_hill)
uint32 invalid_samples                # measurements present but unusable (inf, absurd power)
float64 noise_scale                   # measurement noise / the configured level [1]

float64 consumption_wh_per_km         # the calibrated model's terminal energy per km on
#                                       reference_cycle with the persistent corrections (road
#                                       load factors, steady unlogged draw) and the aux draw of
#                                       late [Wh/km]: what a range estimator blends with the
#                                       history (core.calibration.ReferenceConsumption)
float64 consumption_std_wh_per_km     # its 1 sigma from the calibration's covariance [Wh/km]
string reference_cycle                # the reference drive (a shipped cycle name)
