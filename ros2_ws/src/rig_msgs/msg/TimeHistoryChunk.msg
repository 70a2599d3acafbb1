# One piece of a time history too large for one message (a 24-channel 30-minute drive at
# 512 Hz is 177 MB): the samples [first_sample, first_sample + samples in `part`) of a record
# of total_samples, piece `index` of `count`. A receiver reassembles the pieces of one
# part.id, in any order, into the record `part` describes (rig_contract.chunks); the record is
# complete when all `count` pieces arrived. Records up to rig_contract.chunks.CHUNK_BYTES
# travel as one rig_msgs/TimeHistory, as do all records for a peer that does not subscribe to
# the chunk topics (rig/drive_chunks, rig/response_chunks).

uint32 index                 # 0 .. count - 1
uint32 count                 # pieces of the record
uint32 first_sample          # where this piece starts in the record
uint32 total_samples         # samples of the whole record
rig_msgs/TimeHistory part    # the record's header, id, rig_name, kind, purpose, iteration and sample
                             # rate, and every channel's name, unit and this piece's samples
