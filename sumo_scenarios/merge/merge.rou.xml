<?xml version="1.0" encoding="UTF-8"?>
<!-- Vehicle types and the single route of the merge scenario. No vehicles are
     defined here: levelk_sumo.sumo.bridge.SumoBridge adds them at run time.
     car, ego, blocked: moved externally (moveToXY, speedMode 0, laneChangeMode 0), so their
     car-following / lane-change models never act.
     sumo_car: the template of the level-0 cars SUMO drives itself under `traffic: sumo`
     (docs/traffic.md). Each such car gets a vType of its own per episode, these attributes with
     its Table I draw in place of accel, decel, tau, minGap, delta and maxSpeed, max_brake as
     emergencyDecel and its cooperation c as lcCooperative and lcCooperativeSpeed
     (levelk_sumo.sumo.traffic). Under `traffic: paper` it is never used.
     ghost: the invisible stand-in for the part of an external car reaching into a neighbouring
     lane (traffic: sumo); sized per step.
     Sizes: length 4.0 m, width 1.8 m, minGap 0 m (docs/model.md section 1). -->
<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <vType id="car" vClass="passenger" guiShape="passenger" length="4.0" width="1.8" minGap="0.0"
           accel="10.0" decel="10.0" emergencyDecel="20.0" maxSpeed="30.0" sigma="0.0" color="255,200,0"/>
    <vType id="ego" vClass="passenger" guiShape="passenger" length="4.0" width="1.8" minGap="0.0"
           accel="10.0" decel="10.0" emergencyDecel="20.0" maxSpeed="30.0" sigma="0.0" color="220,30,30"/>
    <vType id="blocked" vClass="passenger" guiShape="passenger" length="4.0" width="1.8" minGap="0.0"
           accel="10.0" decel="10.0" emergencyDecel="20.0" maxSpeed="30.0" sigma="0.0" color="90,90,90"/>
    <vType id="sumo_car" vClass="passenger" guiShape="passenger" length="4.0" width="1.8" minGap="0.0"
           accel="3.0" decel="2.0" emergencyDecel="8.0" maxSpeed="5.0" sigma="0.0" color="255,200,0"
           speedFactor="1" speedDev="0" carFollowModel="IDM" delta="4.0" tau="4.0" collisionMinGapFactor="0"
           laneChangeModel="SL2015" latAlignment="center" lcKeepRight="0"/>
    <vType id="ghost" vClass="passenger" guiShape="passenger" length="4.0" width="1.8" minGap="0.0"
           accel="10.0" decel="10.0" emergencyDecel="20.0" maxSpeed="30.0" sigma="0.0" color="0,0,0,0"/>
    <route id="r0" edges="road"/>
</routes>
