<?xml version="1.0" encoding="UTF-8"?>
<!-- Straight 2-lane merge road (Bouton et al. ITSC 2020 reproduction).
     The node line (y = 6.0) is the LEFT border of the edge: with the default
     spreadType "right" the two 3.0 m lanes lie to its right, so lane 0 (bottom)
     has its centre at y = 1.5 m and lane 1 (top) at y = 4.5 m.
     Rebuild merge.net.xml with `make net` (python -m levelk_sumo.sumo.netbuild). -->
<nodes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/nodes_file.xsd">
    <node id="west" x="0.0" y="6.0" type="dead_end"/>
    <node id="east" x="1000.0" y="6.0" type="dead_end"/>
</nodes>
