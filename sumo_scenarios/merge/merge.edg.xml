<?xml version="1.0" encoding="UTF-8"?>
<!-- One edge `road`, west -> east, 1000 m, 2 lanes of 3.0 m, spreadType right (default). -->
<edges xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/edges_file.xsd">
    <edge id="road" from="west" to="east" type="merge2" numLanes="2" speed="13.89" width="3.0" spreadType="right"/>
</edges>
