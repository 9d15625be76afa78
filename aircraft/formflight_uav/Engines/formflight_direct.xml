<?xml version="1.0"?>
<!-- formflight (MIT): direct thruster paired with the zero-power engine (produces no force). -->
<direct name="formflight_direct">
</direct>
