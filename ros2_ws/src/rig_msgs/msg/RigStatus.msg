# State of the rig controller, published periodically (transient local) and on every change.
uint8 STATE_IDLE = 0
uint8 STATE_PLAYING = 1
uint8 STATE_TRIPPED = 2      # an interlock fired; drives are refused until the rig/reset service clears it
uint8 STATE_FAULT = 3        # the rig cannot play (hydraulics off, a model failure ...); rig/reset clears it

std_msgs/Header header
string rig_name              # e.g. "suspension", "published"
uint8 state                  # STATE_*
string reason                # why tripped/faulted (one line), empty otherwise
string channel               # the channel that tripped, if any
string drive_id              # the playout in progress or last played
float64 progress             # 0..1 of the current playout
float64 sample_rate          # Hz the rig plays drive files at
string[] drive_channels      # names of the drive channels, in order
string[] drive_units
string[] response_channels   # names of the response channels, in order
string[] response_units
float64[] drive_limits       # per drive channel, |u| above this trips (same unit as the drive)
float64[] response_limits    # per response channel, |y| above this trips
uint32 playouts_completed    # since start
float64 status_period        # s between two status messages (the heartbeat); a client may call the
                             # rig dead after three silent periods
string kernel                # what computes the responses (an emulated rig's backend; a real rig: empty)
string model                 # the rig's model or type (an emulated rig: its preset; a real rig: its type
                             # or serial); a resumed campaign continues only on the rig it ran on
string instance_id           # this run of the rig's controller, new at every start (rig_sim: a UUID);
                             # a client that sees it change knows the rig restarted and resends its drive
