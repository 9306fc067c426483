"""The onboard timing: one table, read by the loop, the recorder, the model, the PID, the ToF driver and the
harness's reports (the paper's control-loop timing figure)."""

SUB_STEP_S = 0.009  # one sub-action: the loop's tick, one MSP_SET_RAW_RC to the FC
SUB_ACTIONS = 8  # sub-actions per model step, chosen together by the controller
STEP_S = 0.072  # one model step, SUB_ACTIONS * SUB_STEP_S: the loop reads the ToF ring and asks the controller
STEP_MS = 72  # the same, in the ToF driver's units (its inter-measurement period)
# Intervals between an action's choice and its flight: the controller chooses actions[t+1] at t (the loop's
# fly_after); which recorded action drives z_t -> z_{t+1} is the model's data.action_delay, by default this.
ACTION_DELAY = 1
