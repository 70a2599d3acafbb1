"""The campaign record (``campaign.mcap``): writing it as the campaign goes, reading and recovering it.

* :mod:`.writer`: :class:`~.writer.CampaignRecorder`, the Observer that writes the record
  (with :mod:`.worker`, :mod:`.playout`, :mod:`.timeline`, :mod:`.frames`, :mod:`.messages`,
  :mod:`.cdr`, :mod:`.schema`, :mod:`.mcapfile` under it);
* :mod:`.reader`: reading a record without ROS, complete or cut short (the ``runs`` tool);
* :mod:`.recover`: a record cut short by a crash made complete again (``runs recover``);
* :mod:`.topics`: the topic table both sides share.

Importing this package imports none of them (the reader must work without ROS).
"""
