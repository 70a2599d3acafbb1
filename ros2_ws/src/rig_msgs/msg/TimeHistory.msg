# A multi-channel time history: a drive file, a response record or a target.
# All channels share one sample rate and hold the same number of samples.

uint8 PURPOSE_UNSPECIFIED = 0
uint8 PURPOSE_IDENTIFICATION = 1   # system-identification noise (white-pink), FRF estimate
uint8 PURPOSE_INITIAL = 2          # first drive, u0 = level * Z r (10 % for specimen safety)
uint8 PURPOSE_ESTIMATING = 3       # QNILC estimating playout u_k + lambda d_k (eq 22)
uint8 PURPOSE_ITERATION = 4        # an iteration drive u_{k+1}
uint8 PURPOSE_REJECTED = 5         # an iteration drive played but rejected by the safeguard
uint8 PURPOSE_TARGET = 10          # the target r (not played)

uint8 KIND_DRIVE = 0
uint8 KIND_RESPONSE = 1
uint8 KIND_TARGET = 2

std_msgs/Header header      # stamp: when the record was made; frame_id unused
string id                   # unique id; a response carries the id of the drive that produced it
string rig_name             # drives: the rig this drive is for (a rig ignores drives addressed to another);
                            # responses: the rig that played it; targets: empty
uint8 kind                  # KIND_*
uint8 purpose               # PURPOSE_*
int32 iteration             # ILC iteration index k this record belongs to (-1 if none)
float64 sample_rate         # Hz
rig_msgs/Channel[] channels
float64 deadline_s          # drives: the requester waits at most this long for the answer (all its retries
                            # included); a rig neither starts nor goes on playing the drive once this long
                            # has passed since it received it (it ramps down: RESULT_ABORTED). 0: none
float64 lease_s             # drives: while it waits, the requester renews its lease on the drive on
                            # rig/playout_lease (rig_msgs/PlayoutLease); a rig whose lease was not renewed
                            # for this long ramps the drive down (RESULT_ABORTED). 0: no lease
