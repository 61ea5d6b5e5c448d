# Parameters of uam_bridge/mavlink_bridge (see docs/bridge.md and bridge_node.py).
# Defaults suit PX4 SITL / a companion computer listening for the autopilot on UDP 14540.
# /**/mavlink_bridge: this node in any namespace (a plain "mavlink_bridge:" would apply in the root one only)
/**/mavlink_bridge:
  ros__parameters:
    fcu_url: 'udpin:0.0.0.0:14540'   # serial example: '/dev/ttyACM0' with baud
    baud: 921600
    autopilot: 'auto'                # auto | px4 | ardupilot
    target_system: 0                 # 0 = take it from the first autopilot heartbeat
    target_component: 1
    source_system: 1
    source_component: 191            # MAV_COMP_ID_ONBOARD_COMPUTER
    hover_thrust: 0.5                # PX4 MPC_THR_HOVER / ArduPilot MOT_THST_HOVER
    thrust_model: 'quadratic'        # linear | quadratic; rotor thrust grows as the square of the command: a linear
                                     # model doubles the thrust gain near hover on such a vehicle (README, Realism)
    setpoint_rate_hz: 50.0
    command_timeout_s: 0.2           # -> level hover setpoint
    failsafe_timeout_s: 1.0          # -> hold mode requested
    failsafe_mode: 'hold'            # hold | posctl | land
    hold_mode: 'hold'                # hold | posctl: flies whenever the controller does not command
    link_timeout_s: 3.0
    attitude_rate_hz: 100.0
    ack_timeout_s: 0.5
    command_retries: 2
    mavlink_signing_key: ''          # 64 hex digits or a passphrase; '' = unsigned
    max_tilt_rad: 0.6
    yaw_ref_rad: 0.0
    hold_current_yaw: true
    max_offboard_loss_s: 0.5         # longest COM_OF_LOSS_T / GUID_TIMEOUT accepted (docs/safety.md rule 16); <= 0: no check
    offboard_loss_check: 'refuse'    # refuse (fcu/offboard true refused above it or while unknown) | warn | off
    resume_offboard: true            # keep the offboard intent through a hand-over (the next commands fly)
    spin_rate_hz: 150.0              # the link polled (wake_on_input false, or a tcpin connection); docs/bridge.md
    wake_on_input: false             # true: service the link when the autopilot sends (a thread waits on it)
    due_rate_hz: 50.0                # then the timer: heartbeat, setpoint top-up, watchdog, exchanges
    input_nice: 10                   # the waiting thread's nice value (must not preempt the executor)
