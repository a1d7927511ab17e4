<?xml version="1.0" encoding="UTF-8"?>
<!-- sumo-gui view settings for the merge scenario (loaded by SumoBridge(gui=True)).
     Vehicles: drawn with their real-world shape (guiShape, vehicleQuality 3 = "raw shapes")
     and coloured "given vehicle/type/route color" (vehicleMode 0): the colour set by
     SumoBridge.set_colors (by level / cooperation), else the vType colour
     (car yellow, ego red, blocked grey). The viewport is centred on the road at x = 300 m. -->
<viewsettings>
    <scheme name="levelk_merge">
        <opengl antialiase="1" dither="0"/>
        <background backgroundColor="40,110,40" showGrid="0"/>
        <edges laneEdgeMode="0" laneShowBorders="1" showLinkDecals="0" showRails="0" hideConnectors="1" widthExaggeration="1.00"/>
        <vehicles vehicleMode="0" vehicleQuality="3" minVehicleSize="1.00" vehicleExaggeration="1.00" showBlinker="1" vehicleName_show="0"/>
        <junctions junctionMode="0" drawLinkTLIndex_show="0" drawLinkJunctionIndex_show="0" junctionName_show="0"/>
    </scheme>
    <viewport zoom="700" x="300.00" y="3.00" angle="0.00"/>
    <delay value="0"/>
</viewsettings>
