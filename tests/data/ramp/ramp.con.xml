<?xml version="1.0" encoding="UTF-8"?>
<connections>
    <connection from="main0" to="accel" fromLane="0" toLane="1"/>
    <connection from="main0" to="accel" fromLane="1" toLane="2"/>
    <connection from="main0" to="accel" fromLane="2" toLane="3"/>
    <connection from="onramp" to="accel" fromLane="0" toLane="0"/>
    <connection from="accel" to="curve" fromLane="1" toLane="0"/>
    <connection from="accel" to="curve" fromLane="2" toLane="1"/>
    <connection from="accel" to="curve" fromLane="3" toLane="2"/>
    <connection from="curve" to="main2" fromLane="0" toLane="0"/>
    <connection from="curve" to="main2" fromLane="1" toLane="1"/>
    <connection from="curve" to="main2" fromLane="2" toLane="2"/>
    <connection from="side" to="main2" fromLane="0" toLane="0"/>
    <connection from="main2" to="main3" fromLane="0" toLane="0"/>
    <connection from="main2" to="main3" fromLane="1" toLane="1"/>
    <connection from="main2" to="main3" fromLane="2" toLane="2"/>
    <connection from="main2" to="offramp" fromLane="0" toLane="0"/>
</connections>
