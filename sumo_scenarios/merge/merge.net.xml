<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-13T07:53:54.895288+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="merge.nod.xml"/>
        <edge-files value="merge.edg.xml"/>
        <type-files value="merge.typ.xml"/>
    </input>

    <output>
        <output-file value="merge.net.xml"/>
    </output>

    <processing>
        <geometry.remove value="false"/>
        <offset.disable-normalization value="true"/>
    </processing>

    <junctions>
        <no-internal-links value="true"/>
        <no-turnarounds value="true"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,6.00,1000.00,6.00" origBoundary="0.00,6.00,1000.00,6.00" projParameter="!"/>

    <type id="merge2" priority="1" numLanes="2" speed="13.89" width="3.00"/>

    <edge id="road" from="west" to="east" priority="1" type="merge2">
        <lane id="road_0" index="0" speed="13.89" length="1000.00" width="3.00" shape="0.00,1.50 1000.00,1.50"/>
        <lane id="road_1" index="1" speed="13.89" length="1000.00" width="3.00" shape="0.00,4.50 1000.00,4.50"/>
    </edge>

    <junction id="east" type="dead_end" x="1000.00" y="6.00" incLanes="road_0 road_1" intLanes="" shape="1000.00,0.00 1000.00,6.00"/>
    <junction id="west" type="dead_end" x="0.00" y="6.00" incLanes="" intLanes="" shape="0.00,6.00 0.00,0.00"/>

</net>
