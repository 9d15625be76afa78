<?xml version="1.0"?>
<!-- formflight (MIT): zero-power engine; it only gives the aircraft a throttle channel. Thrust is an external force. -->
<electric_engine name="formflight_dummy">
 <power unit="WATTS"> 0 </power>
</electric_engine>
