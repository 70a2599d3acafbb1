# ILC -> rig (rig/playout_lease): the requester of a drive still waits for its answer.
# Sent while it waits (about every 0.5 s, and only while the rig's status keeps coming). A rig
# playing (or holding queued) a drive whose lease_s > 0 compares elapsed_s with its own time since
# it received the drive: when the requester has been silent for longer than lease_s, or a lease
# with elapsed_s < 0 (the requester gave the drive up) arrives, the rig ramps the drive down and
# answers RESULT_ABORTED; a drive not started yet is answered RESULT_REJECTED, not played.

std_msgs/Header header
string drive_id              # the drive this lease is for
string rig_name              # the rig the drive is addressed to
float64 elapsed_s            # the requester's seconds since it first sent the drive; < 0: given up
