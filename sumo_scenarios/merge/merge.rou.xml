<?xml version="1.0" encoding="UTF-8"?>
<!-- Vehicle types and the single route of the merge scenario. No vehicles are
     defined here: levelk_sumo.sumo.bridge.SumoBridge adds them at run time and
     moves every car externally (moveToXY, speedMode 0, laneChangeMode 0), so the
     car-following / lane-change models below never act.
     Sizes: length 4.0 m, width 1.8 m, minGap 0 m (docs/model.md section 1). -->
<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <vType id="car" vClass="passenger" guiShape="passenger" length="4.0" width="1.8" minGap="0.0"
           accel="10.0" decel="10.0" emergencyDecel="20.0" maxSpeed="30.0" sigma="0.0" color="255,200,0"/>
    <vType id="ego" vClass="passenger" guiShape="passenger" length="4.0" width="1.8" minGap="0.0"
           accel="10.0" decel="10.0" emergencyDecel="20.0" maxSpeed="30.0" sigma="0.0" color="220,30,30"/>
    <vType id="blocked" vClass="passenger" guiShape="passenger" length="4.0" width="1.8" minGap="0.0"
           accel="10.0" decel="10.0" emergencyDecel="20.0" maxSpeed="30.0" sigma="0.0" color="90,90,90"/>
    <route id="r0" edges="road"/>
</routes>
