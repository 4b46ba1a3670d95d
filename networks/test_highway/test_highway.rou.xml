<?xml version="1.0" encoding="UTF-8"?>
<routes>
    <vType id="ego65" vClass="passenger" maxSpeed="29.0576" desiredMaxSpeed="29.0576" speedFactor="1" speedDev="0"/>
    <vType id="ego75" vClass="passenger" maxSpeed="33.5280" desiredMaxSpeed="33.5280" speedFactor="1" speedDev="0"/>
    <route id="highway" edges="s00 s01 s02 s03 s04 s05 s06 s07 s08 s09 s10 s11 s12 s13 s14 s15 s16 s17 s18 s19 s20 s21 s22"/>
</routes>
