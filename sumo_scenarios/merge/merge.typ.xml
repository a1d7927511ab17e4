<?xml version="1.0" encoding="UTF-8"?>
<!-- Edge type of the merge road: 2 lanes of 3.0 m, 13.89 m/s (50 km/h). -->
<types xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/types_file.xsd">
    <type id="merge2" numLanes="2" speed="13.89" width="3.0" priority="1"/>
</types>
