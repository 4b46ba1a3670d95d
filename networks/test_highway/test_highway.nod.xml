<?xml version="1.0" encoding="UTF-8"?>
<nodes>
    <node id="n00" x="0.000000" y="0.000000" type="priority"/>
    <node id="n01" x="400.000000" y="0.000000" type="priority"/>
    <node id="n02" x="800.000000" y="0.000000" type="priority"/>
    <node id="n03" x="1486.769814" y="464.414764" type="priority"/>
    <node id="n04" x="1635.734807" y="835.641690" type="priority"/>
    <node id="n05" x="2345.522627" y="1234.782094" type="priority"/>
    <node id="n06" x="2740.112483" y="1169.216516" type="priority"/>
    <node id="n07" x="3532.036260" y="1455.575844" type="priority"/>
    <node id="n08" x="3793.435732" y="1758.346906" type="priority"/>
    <node id="n09" x="4594.760194" y="1953.493874" type="priority"/>
    <node id="n10" x="4966.101619" y="1804.814536" type="priority"/>
    <node id="n11" x="5730.779200" y="2065.744621" type="priority"/>
    <node id="n12" x="5933.778634" y="2410.405657" type="priority"/>
    <node id="n13" x="6666.979698" y="2818.985988" type="priority"/>
    <node id="n14" x="7066.885317" y="2810.297113" type="priority"/>
    <node id="n15" x="7731.605396" y="3290.220912" type="priority"/>
    <node id="n16" x="7849.202897" y="3672.543849" type="priority"/>
    <node id="n17" x="8450.811899" y="4265.330367" type="priority"/>
    <node id="n18" x="8834.830307" y="4377.267235" type="priority"/>
    <node id="n19" x="9396.984893" y="4996.443451" type="priority"/>
    <node id="n20" x="9471.415193" y="5389.457612" type="priority"/>
    <node id="n21" x="10044.358661" y="5993.967899" type="priority"/>
    <node id="n22" x="10432.820278" y="6089.349089" type="priority"/>
    <node id="n23" x="10821.281896" y="6184.730279" type="priority"/>
</nodes>
